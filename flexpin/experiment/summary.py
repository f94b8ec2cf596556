"""RMS and maximum tip errors per case, ratios between the laws, and the paper's claims checked.

RMS values are taken over every output sample of a run, 0 ≤ t ≤ t_end (spacing ``dt_out``;
the last interval shorter when dt_out does not divide t_final: the mean of the samples), per coordinate of ρ̃ = ρ − ρ_d and of ρ̃̇ = ρ̇ − ρ̇_d (angle errors wrapped to
(−π, π]).
"""

from __future__ import annotations

import numpy as np

from ..control.gains import _estimate_scale
from ..errors import InputError
from ..model.payload import PARAM_NAMES
from ..sim.result import Result
from .cases import COORDS, PAPER_CLAIMS, POS_UNITS, RATE_UNITS, _errors_of

__all__ = ["case_summary", "summarize", "ratio_claims"]


# ============================================================================ summary
def _per_coord(a: np.ndarray) -> dict:
    return {c: float(v) for c, v in zip(COORDS, a)}


def case_summary(result: Result) -> dict:
    """RMS and max |error| per coordinate, stability, timing and integrator stats of one run."""
    e, ed = _errors_of(result)
    meta = result.meta or {}
    ok = result.status == "ok"
    finite = np.all(np.isfinite(e), axis=1) & np.all(np.isfinite(ed), axis=1)
    e, ed = e[finite], ed[finite]
    d = dict(
        name=meta.get("name"),
        controller=meta.get("controller"),
        payload_mass=(meta.get("payload") or {}).get("m_t"),
        status=result.status,
        verdict="stable" if ok else "unstable",
        message=result.message,
        diverged_at=None if ok else float(result.t_end),
        t_end=float(result.t_end),
        t_final=meta.get("t_final"),
        n_samples=int(len(e)),
        rms_position=_per_coord(np.sqrt(np.mean(e**2, axis=0))) if len(e) else None,
        max_position=_per_coord(np.abs(e).max(axis=0)) if len(e) else None,
        rms_rate=_per_coord(np.sqrt(np.mean(ed**2, axis=0))) if len(e) else None,
        max_rate=_per_coord(np.abs(ed).max(axis=0)) if len(e) else None,
        wall_s=meta.get("wall_s", (result.stats or {}).get("wall_s")),
        stats=result.stats,
    )
    t = np.asarray(result.t, dtype=float)[: len(finite)][finite]
    if len(e):
        pn = np.linalg.norm(e[:, :3], axis=1)
        d["t_peak_position_error"] = float(t[int(np.argmax(pn))])
        late = t > 10.0
        d["late_max_position_error"] = float(pn[late].max()) if late.any() else None
    th_d = _joint_path(meta.get("trajectory") or {}, t)
    if th_d is not None and len(t):
        th = np.asarray(result.q, dtype=float)[: len(finite)][finite][:, : th_d.shape[1]]
        d["max_joint_deviation"] = (np.abs(th - th_d).max(axis=0)).tolist()
        d["final_joint_deviation"] = (np.abs(th[-1] - th_d[-1])).tolist()
        # sign changes of each joint angle after the start (e.g. the elbow passing straight, θ3 = 0)
        late = t > 0.5
        d["joint_sign_changes"] = [
            [float(x) for x in t[late][1:][np.diff(np.sign(th[late, j])) != 0]] for j in range(th.shape[1])
        ]
    ex = result.extra or {}
    if "tip_deflection" in ex and len(ex["tip_deflection"]):
        dfl = np.asarray(ex["tip_deflection"], dtype=float)[finite]
        d["max_tip_deflection"] = _per_coord(np.abs(dfl).max(axis=0))
        mu = (meta.get("gains") or {}).get("mu")
        if mu is not None:
            d["max_mu_tip_offset"] = _per_coord((1.0 - mu) * np.abs(dfl).max(axis=0))
    if "a_hat" in ex and len(ex["a_hat"]):
        ah = np.asarray(ex["a_hat"], dtype=float)[finite]
        a_true = np.array([(meta.get("payload") or {}).get(k, np.nan) for k in PARAM_NAMES])
        d["a_hat_final"] = dict(zip(PARAM_NAMES, ah[-1].tolist()))
        d["a_true"] = dict(zip(PARAM_NAMES, a_true.tolist()))
        # per-group scale (m_t; max|c_t|; max|J_t|): zero entries of a (c_y, J_xy, …) have no relative error
        scale = _estimate_scale(a_true)
        d["a_hat_final_relative_error"] = dict(zip(PARAM_NAMES, ((ah[-1] - a_true) / scale).tolist()))
        d["a_hat_max_relative"] = dict(zip(PARAM_NAMES, (np.abs(ah).max(axis=0) / scale).tolist()))
        d["a_hat_scale"] = dict(zip(PARAM_NAMES, scale.tolist()))
        half = np.nonzero(ah[:, 0] >= 0.5 * a_true[0])[0]
        d["t_mass_estimate_half"] = float(t[half[0]]) if len(half) else None
    return d


def _joint_path(tr: dict, t: np.ndarray) -> np.ndarray | None:
    """θ_d(t) of a cycloidal trajectory described in result metadata (None for other kinds)."""
    if tr.get("kind") != "CycloidalTrajectory" or "theta_final" not in tr:
        return None
    T = float(tr["T"])
    th0 = np.asarray(tr.get("theta_start", np.zeros(len(tr["theta_final"]))), dtype=float)
    d = np.asarray(tr["theta_final"], dtype=float) - th0
    tc = np.clip(t, 0.0, T)
    s = tc / T - np.sin(2.0 * np.pi * tc / T) / (2.0 * np.pi)
    return th0 + np.outer(s, d)


def _ratio(a: dict | None, b: dict | None) -> dict | None:
    if not a or not b:
        return None
    return {c: (a[c] / b[c] if b[c] > 0 else float("inf")) for c in COORDS}


def summarize(results: dict) -> dict:
    """The tables of the report from a set of runs.

    Parameters
    ----------
    results : dict[str, Result]
        Runs keyed by name; the paper's names are ``pd_15000kg``, ``fixed_15000kg``,
        ``adaptive_15000kg``, ``adaptive_1500kg``, ``adaptive_375kg`` (:data:`PAPER_CASES`).

    Returns
    -------
    dict
        cases (per run: RMS/max position and rate errors per coordinate, verdict, divergence
        time, wall time, integrator stats), ratios (PD/fixed and fixed/adaptive RMS position
        errors per coordinate), sweep (verdict per payload mass) and claims (each paper claim
        with the measured evidence and whether it holds).
    """
    if not isinstance(results, dict):
        raise InputError("results: expected a dict name -> Result")
    cases = {k: case_summary(r) for k, r in results.items()}
    g = lambda k, f: (cases.get(k) or {}).get(f)  # noqa: E731
    ratios = {
        "pd_over_fixed_rms_position": _ratio(g("pd_15000kg", "rms_position"), g("fixed_15000kg", "rms_position")),
        "fixed_over_adaptive_rms_position": _ratio(
            g("fixed_15000kg", "rms_position"), g("adaptive_15000kg", "rms_position")
        ),
        "pd_over_fixed_rms_rate": _ratio(g("pd_15000kg", "rms_rate"), g("fixed_15000kg", "rms_rate")),
        "fixed_over_adaptive_rms_rate": _ratio(g("fixed_15000kg", "rms_rate"), g("adaptive_15000kg", "rms_rate")),
        "adaptive_1500_over_15000_rms_position": _ratio(
            g("adaptive_1500kg", "rms_position"), g("adaptive_15000kg", "rms_position")
        ),
    }
    sweep = {}
    for k, c in cases.items():
        if c.get("controller") == "adaptive" and c.get("payload_mass") is not None:
            sweep[f"{c['payload_mass']:g}"] = dict(
                verdict=c["verdict"], diverged_at=c["diverged_at"], message=c["message"], name=k
            )
    claims = _claims(cases, ratios)
    return dict(
        cases=cases,
        ratios=ratios,
        sweep=sweep,
        claims=claims,
        coords=list(COORDS),
        units=dict(position=list(POS_UNITS), rate=list(RATE_UNITS)),
        rms_definition="RMS over all output samples 0 <= t <= t_end of rho - rho_d (angles wrapped)",
    )


def ratio_claims(ratios: dict) -> dict:
    """The paper's two accuracy claims checked on RMS ratios per coordinate, by the criteria of
    :func:`summarize`: ``{"fixed_vs_pd": {..., "holds"}, "adaptive_vs_fixed": {..., "holds"}}``.

    Parameters
    ----------
    ratios : dict
        ``pd_over_fixed_rms_position`` and/or ``fixed_over_adaptive_rms_position``, each a dict
        coordinate -> ratio.
    """
    return _claims({}, ratios)


def _claims(cases: dict, ratios: dict) -> dict:
    out = {}
    r = ratios.get("pd_over_fixed_rms_position")
    if r:
        out["fixed_vs_pd"] = dict(
            paper=PAPER_CLAIMS["fixed_vs_pd"],
            measured=r,
            min_ratio=min(r.values()),
            criterion="PD/fixed RMS position ratio >= 10 in every coordinate",
            holds=bool(min(r.values()) >= 10.0),
        )
    r = ratios.get("fixed_over_adaptive_rms_position")
    if r:
        gm = float(np.exp(np.mean(np.log(list(r.values())))))
        out["adaptive_vs_fixed"] = dict(
            paper=PAPER_CLAIMS["adaptive_vs_fixed"],
            measured=r,
            geometric_mean=gm,
            criterion="geometric mean over the coordinates of fixed/adaptive RMS position ratio within [2.5, 6]",
            holds=bool(2.5 <= gm <= 6.0),
        )
    c = cases.get("adaptive_15000kg")
    if c and c.get("a_hat_final_relative_error"):
        rel = c["a_hat_final_relative_error"]
        out["estimates"] = dict(
            paper=PAPER_CLAIMS["estimates"],
            final_relative_error=rel,
            criterion="some final estimate off by more than 5 % of its scale",
            holds=bool(max(abs(v) for v in rel.values()) > 0.05),
        )
    c = cases.get("adaptive_1500kg")
    if c:
        out["stable_1500"] = dict(
            paper=PAPER_CLAIMS["stable_1500"], verdict=c["verdict"], holds=c["verdict"] == "stable"
        )
    c = cases.get("adaptive_375kg")
    if c:
        out["unstable_375"] = dict(
            paper=PAPER_CLAIMS["unstable_375"],
            verdict=c["verdict"],
            diverged_at=c["diverged_at"],
            message=c["message"],
            holds=c["verdict"] == "unstable",
        )
    return out
