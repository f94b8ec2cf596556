"""The paper's numerical example (§4): cases, payload sweep, RMS tables, result files, reproduce.

* :func:`run_case` — one run of the exact truth model under one of the three μ-tip controllers
  ("pd": â ≡ 0, "fixed": â ≡ a, "adaptive": â(0) = 0), the paper's defaults everywhere: SRMS with
  flexible booms, 15 000 kg payload, the 20 s cycloidal manoeuvre run to 30 s, gains of
  :class:`flexpin.control.PaperGains`.  The result carries the time histories the figures need
  in ``Result.extra`` and a full description in ``Result.meta``.
* :func:`write_case` — ``name.npz`` (every time history) and ``name_errors.csv`` (tip errors).
* :func:`summarize` — RMS/max tip errors per coordinate, ratios, stability verdicts, wall times.
* :func:`reproduce` — the whole §4: three controllers at 15 000 kg and the adaptive payload
  sweep {15 000, 1 500, 375} kg, in parallel processes; files, ``summary.json``, Figs. 4–8 and
  ``report.md``.  ``flexpin reproduce --out DIR`` on the command line.

RMS values are taken over every output sample of a run, 0 ≤ t ≤ t_end (uniform spacing
``dt_out``), per coordinate of ρ̃ = ρ − ρ_d and of ρ̃̇ = ρ̇ − ρ̇_d (angle errors wrapped to
(−π, π]).
"""
from __future__ import annotations

import csv
import io
import json
import time
from pathlib import Path

import numpy as np

from .control import (CONTROLLERS, FixedParameterController, PaperGains, _estimate_scale,
                      make_controller)
from .errors import InputError
from .interfaces import Measurement
from .payload import PARAM_NAMES, Payload
from .results import _jsonable, atomic_write_text, save_result
from .simulate import Result, simulate
from .trajectory import CycloidalTrajectory

__all__ = ["run_case", "write_case", "summarize", "reproduce", "add_cli", "COORDS", "PAPER_CLAIMS",
           "PAPER_CASES", "SWEEP_MASSES", "case_name"]

#: Names and units of the six tip coordinates ρ = [x y z ψ1 ψ2 ψ3].
COORDS = ("x", "y", "z", "psi1", "psi2", "psi3")
POS_UNITS = ("m", "m", "m", "rad", "rad", "rad")
RATE_UNITS = ("m/s", "m/s", "m/s", "rad/s", "rad/s", "rad/s")

#: Payload masses of the paper's sweep (kg), c_t and J_t scaled linearly.
SWEEP_MASSES = (15000.0, 1500.0, 375.0)

#: What §4 claims, for the side-by-side table of the report.
PAPER_CLAIMS = {
    "fixed_vs_pd": "fixed-parameter RMS position errors at least 10x smaller than PD",
    "adaptive_vs_fixed": "adaptive RMS position errors about 4x smaller than fixed-parameter",
    "estimates": "parameter estimates do not converge to the true values",
    "stable_1500": "adaptive law stable with good tracking at m_t = 1500 kg, errors very similar to 15 000 kg",
    "unstable_375": "adaptive law unstable at m_t = 375 kg (parameter estimates diverge)",
}

_GAIN_KEYS = ("Omega_c", "mu", "Lambda", "K_d", "Gamma", "design_payload_mass")


def case_name(controller: str, payload_mass: float) -> str:
    """File stem of a case, e.g. ``adaptive_1500kg``."""
    return f"{controller}_{payload_mass:g}kg"


#: The runs of :func:`reproduce`: (name, controller, payload mass).
PAPER_CASES = tuple([(case_name(c, 15000.0), c, 15000.0) for c in ("pd", "fixed", "adaptive")]
                    + [(case_name("adaptive", m), "adaptive", m) for m in SWEEP_MASSES[1:]])


# ============================================================================ one case
def _positive(x, name: str, unit: str, symbol: str) -> float:
    """``x`` as a finite float > 0, or an :class:`InputError` naming ``name`` and its unit."""
    try:
        v = float(x)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name}: expected a number of {unit}, got {x!r}") from exc
    if not (np.isfinite(v) and v > 0):
        raise InputError(f"{name}: must be a finite number > 0 {symbol}, got {x!r}")
    return v


def _resolve_payload(payload, payload_mass) -> Payload | None:
    if payload is not None and not isinstance(payload, Payload):
        raise InputError(f"payload: expected a flexpin.Payload, got {type(payload).__name__}")
    if payload_mass is None:
        return payload
    m = _positive(payload_mass, "payload_mass", "kg", "kg")
    return (payload or Payload.paper()).scaled(m)


def _design_gains(gains: dict | None, payload: Payload, trajectory) -> PaperGains:
    g = dict(gains or {})
    unknown = sorted(set(g) - set(_GAIN_KEYS))
    if unknown:
        raise InputError(f"gains.{unknown[0]}: unknown gain; known gains are {list(_GAIN_KEYS)}")
    design = payload
    dm = g.pop("design_payload_mass", None)
    if dm is not None:
        design = _resolve_payload(payload, dm)
    return PaperGains.design(design, trajectory, **g)


def _tqdm():
    """tqdm's class: the notebook-aware one in Jupyter, else the terminal one (``tqdm.auto``
    imports asyncio: 80 ms against 40 ms)."""
    import sys

    if "ipykernel" in sys.modules:
        from tqdm.auto import tqdm
    else:
        from tqdm import tqdm
    return tqdm


class _DelayedBar:
    """A tqdm bar of simulated time, shown once the run has lasted :attr:`DELAY` s of wall time:
    a run that ends sooner (a 30 s paper run takes ~0.7 s) shows none and does not import tqdm
    (40–80 ms: a tenth of such a run).  Called with the simulated time t."""

    DELAY = 1.0

    def __init__(self, t_final: float, name: str):
        self.t_final, self.name = t_final, name
        self.start = time.perf_counter()
        self.bar = None
        self.shown = 0.0

    def __call__(self, t) -> None:
        t = min(float(t), self.t_final)
        if self.bar is None:
            if time.perf_counter() - self.start < self.DELAY or t >= self.t_final:
                return
            tqdm = _tqdm()
            self.bar = tqdm(total=round(self.t_final, 3), desc=self.name, unit="s", leave=True,
                            bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.2f}/{total:.2f} s "
                                       "[{elapsed}<{remaining}]")
            self.bar.start_t = self.bar.last_print_t = self.start - time.perf_counter() + self.bar._time()
        if t - self.shown >= 0.01 * self.t_final or t >= self.t_final:
            self.bar.n = round(t, 3)      # set, not accumulate: no rounding drift past the total
            self.bar.refresh()
            self.shown = t

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _progress_bar(enabled: bool, t_final: float, name: str):
    if not enabled:
        return None, None
    bar = _DelayedBar(t_final, name)
    return bar, bar


def run_case(controller: str, *, payload: Payload | None = None, payload_mass: float | None = None,
             t_final: float = 30.0, arm=None, trajectory=None, gains: dict | None = None, a_hat0=None,
             rtol: float = 1e-6, dt_out: float = 0.01, progress: bool = False,
             name: str | None = None, progress_callback=None) -> Result:
    """One run of the paper's example on the exact truth model.

    Parameters
    ----------
    controller : {"pd", "fixed", "adaptive"}
        PD alone (â ≡ 0), fixed parameters (â ≡ a, the true payload), adaptive (â(0) = a_hat0).
    payload : Payload, optional
        The true payload; ``Payload.paper()`` (15 000 kg) by default.
    payload_mass : float, optional
        Scale ``payload`` (or the paper's) linearly to this mass (c_t, J_t ∝ m_t), as the
        paper's sweep does.
    t_final : float
        End of the run (s); 30 s shows the settling after the 20 s manoeuvre.
    arm : FlexibleArm, optional
        The truth model; by default ``flexpin.srms(payload=payload)``.  If given, it carries the
        true payload (``payload`` may then only repeat it).
    trajectory : CycloidalTrajectory, optional
        The prescribed motion; the paper's by default.
    gains : dict, optional
        Overrides of :meth:`flexpin.control.PaperGains.design`: ``Omega_c``, ``mu``, ``Lambda``,
        ``K_d``, ``Gamma``, and ``design_payload_mass`` (design K_d and Γ for the payload scaled to
        this mass instead of the true one; the paper designs with the true payload).
    a_hat0 : array_like (10,), optional
        â(0) of the adaptive law (zero by default).
    rtol, dt_out : float
        Integrator tolerance and output spacing (s).
    progress : bool
        Show a tqdm bar of simulated time.
    name : str, optional
        Name of the run (default e.g. ``adaptive_15000kg``).
    progress_callback : callable, optional
        ``f(t)`` after every integrator step (used by :func:`reproduce`).

    Returns
    -------
    Result
        ``status`` "ok", "diverged" (the message gives the time and the bound exceeded) or
        "failed".  ``extra`` holds rho_d, rho_dot_d, tip_error, tip_rate_error, rho_tilde_mu,
        s_mu, tip_deflection (ρ − F(θ), the elastic part of the tip pose) and, for the adaptive
        law, a_hat.  ``meta`` has arm (``arm.describe()``), controller, gains, payload,
        trajectory, stability and timing.
    """
    if controller not in CONTROLLERS:
        raise InputError(f"controller: must be one of {sorted(CONTROLLERS)}, got {controller!r}")
    payload = _resolve_payload(payload, payload_mass)
    if arm is None:
        from .arm import srms

        payload = payload or Payload.paper()
        arm = srms(payload=payload)
    else:
        if getattr(arm, "payload", None) is None:
            raise InputError("arm: the truth model carries no payload; the paper's controllers need one")
        if payload is not None and not np.allclose(payload.params, arm.payload.params, rtol=1e-12, atol=1e-9):
            raise InputError("payload: differs from the payload carried by arm; give one or the other")
        payload = arm.payload
    if a_hat0 is not None and controller != "adaptive":
        raise InputError(f"a_hat0: only used by the adaptive controller, not {controller!r}")
    if trajectory is None:
        trajectory = CycloidalTrajectory.paper(arm.rigid)
    t_final = _positive(t_final, "t_final", "seconds", "s")
    g = _design_gains(gains, payload, trajectory)
    ctrl = make_controller(controller, arm, trajectory, g, a_hat0=a_hat0)
    name = name or case_name(controller, payload.mass)
    bar, cb = _progress_bar(progress, t_final, name)

    def on_step(t):
        if cb is not None:
            cb(t)
        if progress_callback is not None:
            progress_callback(t)

    meta = dict(name=name, controller=controller, arm=arm.describe(), gains=g.to_dict(),
                payload=dict(zip(PARAM_NAMES, payload.params.tolist())),
                design_payload=dict(zip(PARAM_NAMES, g.a_design.tolist())),
                trajectory=_trajectory_meta(trajectory), t_final=t_final, rtol=rtol, dt_out=dt_out,
                bounds=dict(vars(ctrl.bounds)),
                paper="C. J. Damaren, Adaptive control of flexible manipulators carrying large uncertain "
                      "payloads, J. Robotic Systems 13(4), 1996")
    t0 = time.perf_counter()
    try:
        res = simulate(arm, ctrl, t_final, dt_out=dt_out, rtol=rtol, meta=meta,
                       progress=on_step if (cb is not None or progress_callback is not None) else None)
    finally:
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - t0
    res.extra.update(case_signals(res, arm, ctrl))
    res.meta["wall_s"] = wall
    res.meta["stability"] = "stable" if res.status == "ok" else "unstable"
    res.meta["diverged_at"] = None if res.status == "ok" else float(res.t_end)
    return res


def _trajectory_meta(traj) -> dict:
    d = dict(kind=type(traj).__name__)
    for k in ("T", "theta_start", "theta_final"):
        v = getattr(traj, k, None)
        if v is not None:
            d[k] = np.asarray(v).tolist()
    return d


def case_signals(res: Result, arm, ctrl) -> dict:
    """Controller signals of a finished run at its output times (``Result.extra``)."""
    n = arm.n_joints
    keys = ("rho_d", "rho_dot_d", "tip_error", "tip_rate_error", "rho_tilde_mu", "s_mu", "tip_deflection")
    sig = ctrl.signals_many(res.t, res.q[:, :n], res.v[:, :n], res.tip_pose, res.tip_velocity, res.z)
    ex = {k: np.array(sig[i], dtype=float).reshape(len(res.t), 6) for i, k in enumerate(keys)}
    if ctrl.adaptive:
        ex["a_hat"] = np.asarray(res.z, dtype=float).reshape(len(res.t), 10)
    return ex


# ============================================================================ files
def write_case(result: Result, out_dir, name: str) -> dict:
    """Write ``name.npz`` (all time histories and metadata) and ``name_errors.csv``, atomically.

    Parameters
    ----------
    result : Result
        A result of :func:`run_case` (or any result whose ``extra`` has tip_error and
        tip_rate_error).
    out_dir : path
        Folder (created if needed).
    name : str
        File stem.

    Returns
    -------
    dict
        {"npz": path, "csv": path} as strings.
    """
    if not isinstance(name, str) or not name or any(c in name for c in "/\\\0") or name in (".", ".."):
        raise InputError(f"name: must be a plain file stem, got {name!r}")
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError(f"out_dir: {out_dir} exists and is not a folder")
    npz = save_result(result, out_dir / f"{name}.npz")
    e, ed = _errors_of(result)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["t_s"] + [f"e_{c}_{u.replace('/', 'per')}" for c, u in zip(COORDS, POS_UNITS)]
               + [f"e_{c}_dot_{u.replace('/', 'per')}" for c, u in zip(COORDS, RATE_UNITS)])
    row = "%.6g" + ",%.9g" * (e.shape[1] + ed.shape[1]) + "\n"   # (what the writer writes, at half the cost)
    buf.write("".join(row % tuple(r) for r in np.column_stack([np.asarray(result.t, dtype=float), e, ed]).tolist()))
    csvp = atomic_write_text(out_dir / f"{name}_errors.csv", buf.getvalue())
    return {"npz": str(npz), "csv": str(csvp)}


def _errors_of(result: Result) -> tuple[np.ndarray, np.ndarray]:
    ex = result.extra or {}
    if "tip_error" not in ex or "tip_rate_error" not in ex:
        raise InputError("result: has no tip_error/tip_rate_error arrays (not made by flexpin.experiment.run_case)")
    e = np.asarray(ex["tip_error"], dtype=float).reshape(-1, 6)
    ed = np.asarray(ex["tip_rate_error"], dtype=float).reshape(-1, 6)
    return e, ed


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
        name=meta.get("name"), controller=meta.get("controller"),
        payload_mass=(meta.get("payload") or {}).get("m_t"),
        status=result.status, verdict="stable" if ok else "unstable", message=result.message,
        diverged_at=None if ok else float(result.t_end), t_end=float(result.t_end),
        t_final=meta.get("t_final"), n_samples=int(len(e)),
        rms_position=_per_coord(np.sqrt(np.mean(e ** 2, axis=0))) if len(e) else None,
        max_position=_per_coord(np.abs(e).max(axis=0)) if len(e) else None,
        rms_rate=_per_coord(np.sqrt(np.mean(ed ** 2, axis=0))) if len(e) else None,
        max_rate=_per_coord(np.abs(ed).max(axis=0)) if len(e) else None,
        wall_s=meta.get("wall_s", (result.stats or {}).get("wall_s")), stats=result.stats,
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
        d["joint_sign_changes"] = [[float(x) for x in t[late][1:][np.diff(np.sign(th[late, j])) != 0]]
                                   for j in range(th.shape[1])]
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
        "fixed_over_adaptive_rms_position": _ratio(g("fixed_15000kg", "rms_position"),
                                                   g("adaptive_15000kg", "rms_position")),
        "pd_over_fixed_rms_rate": _ratio(g("pd_15000kg", "rms_rate"), g("fixed_15000kg", "rms_rate")),
        "fixed_over_adaptive_rms_rate": _ratio(g("fixed_15000kg", "rms_rate"), g("adaptive_15000kg", "rms_rate")),
        "adaptive_1500_over_15000_rms_position": _ratio(g("adaptive_1500kg", "rms_position"),
                                                        g("adaptive_15000kg", "rms_position")),
    }
    sweep = {}
    for k, c in cases.items():
        if c.get("controller") == "adaptive" and c.get("payload_mass") is not None:
            sweep[f"{c['payload_mass']:g}"] = dict(verdict=c["verdict"], diverged_at=c["diverged_at"],
                                                   message=c["message"], name=k)
    claims = _claims(cases, ratios)
    return dict(cases=cases, ratios=ratios, sweep=sweep, claims=claims, coords=list(COORDS),
                units=dict(position=list(POS_UNITS), rate=list(RATE_UNITS)),
                rms_definition="RMS over all output samples 0 <= t <= t_end of rho - rho_d (angles wrapped)")


def _claims(cases: dict, ratios: dict) -> dict:
    out = {}
    r = ratios.get("pd_over_fixed_rms_position")
    if r:
        out["fixed_vs_pd"] = dict(paper=PAPER_CLAIMS["fixed_vs_pd"], measured=r, min_ratio=min(r.values()),
                                  criterion="PD/fixed RMS position ratio >= 10 in every coordinate",
                                  holds=bool(min(r.values()) >= 10.0))
    r = ratios.get("fixed_over_adaptive_rms_position")
    if r:
        gm = float(np.exp(np.mean(np.log(list(r.values())))))
        out["adaptive_vs_fixed"] = dict(paper=PAPER_CLAIMS["adaptive_vs_fixed"], measured=r, geometric_mean=gm,
                                        criterion="geometric mean over the coordinates of fixed/adaptive RMS "
                                                  "position ratio within [2.5, 6]",
                                        holds=bool(2.5 <= gm <= 6.0))
    c = cases.get("adaptive_15000kg")
    if c and c.get("a_hat_final_relative_error"):
        rel = c["a_hat_final_relative_error"]
        out["estimates"] = dict(paper=PAPER_CLAIMS["estimates"], final_relative_error=rel,
                                criterion="some final estimate off by more than 5 % of its scale",
                                holds=bool(max(abs(v) for v in rel.values()) > 0.05))
    c = cases.get("adaptive_1500kg")
    if c:
        out["stable_1500"] = dict(paper=PAPER_CLAIMS["stable_1500"], verdict=c["verdict"],
                                  holds=c["verdict"] == "stable")
    c = cases.get("adaptive_375kg")
    if c:
        out["unstable_375"] = dict(paper=PAPER_CLAIMS["unstable_375"], verdict=c["verdict"],
                                   diverged_at=c["diverged_at"], message=c["message"],
                                   holds=c["verdict"] == "unstable")
    return out


# ============================================================================ diagnostics
#: Diagnostic runs of :func:`reproduce` (not the paper's): the fixed-parameter law with one
#: ingredient changed, to locate the source of its error.
DIAGNOSTICS = {
    "fixed_rigid_arm": "rigid SRMS (same links and payload): no flexibility, unmodelled link inertia only",
    "fixed_true_jacobian": "true J_theta(theta, q_e) in eq. (30) instead of J_theta(theta, 0) (needs q_e: "
                           "not implementable, diagnostic only)",
    "fixed_eq30_as_printed": "eq. (30) with the hat where the paper prints it: J_theta^T W a - Jhat_theta^T K_d s_mu",
}


_NO_STATE = np.zeros(0)


class _TrueJacobianFixedLaw:
    """τ = Ĵ_θᵀ(θ, q_e) W a − J_θᵀ(θ, q_e) K_d s_μ: the fixed-parameter law with the *flexible* arm's
    Jacobian.  A truth-side torque function ``(t, q, v) -> τ`` (it reads q_e), for diagnosis only."""

    def __init__(self, arm, ctrl):
        self.arm, self.ctrl = arm, ctrl
        self.n = arm.n_joints

    def __call__(self, t, q, v):
        from .kinematics import P_t

        arm, n = self.arm, self.n
        rho, rho_dot = arm.tip_state(q, v)
        w, Ks = self.ctrl.feedforward_and_feedback(float(t), Measurement(q[:n], v[:n], rho, rho_dot), _NO_STATE)
        Jt, _ = arm.tip_jacobians(q)
        return (P_t(rho) @ Jt).T @ w - Jt.T @ Ks

    def _law_data(self):
        """This law for the compiled closed loop (kind TRUE_JACOBIAN: the fixed law's packing and
        the arm's chain for Ĵ_θ(θ, q_e)), or None when either is not compilable."""
        law = self.ctrl._law_data()
        if law is None or self.arm._chain is None or law.zero_ff or law.adaptive or law.as_printed:
            return None
        from ._closed_loop_kernel import TRUE_JACOBIAN

        return law._replace(kind=TRUE_JACOBIAN, fcd=self.arm._chain)


def run_diagnostic(kind: str, *, t_final: float = 30.0, rtol: float = 1e-6, dt_out: float = 0.01,
                   progress_callback=None) -> Result:
    """One of :data:`DIAGNOSTICS` at the paper's 15 000 kg case (a :class:`Result` like run_case's)."""
    from .arm import srms

    if kind not in DIAGNOSTICS:
        raise InputError(f"diagnostic: must be one of {sorted(DIAGNOSTICS)}, got {kind!r}")
    payload = Payload.paper()
    if kind == "fixed_rigid_arm":
        res = run_case("fixed", arm=srms(flexible=False, payload=payload), t_final=t_final, rtol=rtol,
                       dt_out=dt_out, name=kind, progress_callback=progress_callback)
    elif kind == "fixed_eq30_as_printed":
        arm = srms(payload=payload)
        traj = CycloidalTrajectory.paper(arm.rigid)
        g = PaperGains.design(payload, traj)
        ctrl = FixedParameterController(arm, traj, g, eq30="as_printed")
        meta = dict(name=kind, controller="fixed", arm=arm.describe(), gains=g.to_dict(),
                    payload=dict(zip(PARAM_NAMES, payload.params.tolist())), trajectory=_trajectory_meta(traj),
                    t_final=t_final, rtol=rtol, dt_out=dt_out)
        t0 = time.perf_counter()
        res = simulate(arm, ctrl, t_final, dt_out=dt_out, rtol=rtol, progress=progress_callback, meta=meta)
        res.extra.update(case_signals(res, arm, ctrl))
        res.meta["wall_s"] = time.perf_counter() - t0
        res.meta["stability"] = "stable" if res.status == "ok" else "unstable"
    else:
        arm = srms(payload=payload)
        traj = CycloidalTrajectory.paper(arm.rigid)
        g = PaperGains.design(payload, traj)
        ctrl = make_controller("fixed", arm, traj, g)
        meta = dict(name=kind, controller="fixed", arm=arm.describe(), gains=g.to_dict(),
                    payload=dict(zip(PARAM_NAMES, payload.params.tolist())), trajectory=_trajectory_meta(traj),
                    t_final=t_final, rtol=rtol, dt_out=dt_out)
        t0 = time.perf_counter()
        res = simulate(arm, _TrueJacobianFixedLaw(arm, ctrl), t_final, dt_out=dt_out, rtol=rtol,
                       progress=progress_callback, meta=meta)
        res.extra.update(case_signals(res, arm, ctrl))
        res.meta["wall_s"] = time.perf_counter() - t0
        res.meta["stability"] = "stable" if res.status == "ok" else "unstable"
    res.meta["description"] = DIAGNOSTICS[kind]
    res.meta["diagnostic"] = kind
    return res


def feedforward_wrench_error(result: Result, every: int = 10, max_cond: float = 1e4) -> dict | None:
    """How wrong the feed-forward wrench is on the flexible arm, along a fixed-parameter run.

    The law applies τ_ff = Ĵ_θᵀ(θ, 0) W a; on the truth model that torque acts on the payload as
    the wrench f = Ĵ_θ^{-T}(θ, q_e) τ_ff (eq. 6 with the true Jacobian).  Returns the RMS and max of
    |f − W a| / max_t |W a| over the run (force and moment parts separately), skipping the samples
    where Ĵ_θ(θ, q_e) is near-singular (condition number > ``max_cond``: the start at θ = 0);
    None when every sample is.
    """
    from .arm import arm_from_description
    from .kinematics import P_t

    meta = result.meta or {}
    arm = arm_from_description(meta["arm"])
    traj = CycloidalTrajectory.paper(arm.rigid)
    g = PaperGains.design(arm.payload, traj)
    ctrl = make_controller("fixed", arm, traj, g)
    n = arm.n_joints
    wa, err = [], []
    for k in range(0, len(result.t), max(1, int(every))):
        q, v = result.q[k], result.v[k]
        rho, rho_dot = result.tip_pose[k], result.tip_velocity[k]
        tm = ctrl.terms(float(result.t[k]), Measurement(q[:n], v[:n], rho, rho_dot), np.zeros(0))
        w = tm.W @ ctrl.a
        tau_ff = arm.rigid.body_jacobian(q[:n]).T @ w
        Jt, _ = arm.tip_jacobians(q)
        Jh = P_t(rho) @ Jt
        if np.linalg.cond(Jh) > max_cond:     # θ(0) = 0 is a singular configuration of the SRMS
            continue
        f = np.linalg.solve(Jh.T, tau_ff)
        wa.append(w)
        err.append(f - w)
    if not wa:
        return None
    wa, err = np.array(wa), np.array(err)
    out = {}
    for part, sl in (("force", slice(0, 3)), ("moment", slice(3, 6))):
        ref = np.linalg.norm(wa[:, sl], axis=1).max()
        e = np.linalg.norm(err[:, sl], axis=1) / ref
        out[part] = dict(rms_relative=float(np.sqrt(np.mean(e ** 2))), max_relative=float(e.max()),
                         max_abs=float(np.linalg.norm(err[:, sl], axis=1).max()), max_reference=float(ref))
    out["samples"] = int(len(wa))
    # translational feedback stiffness of the PD part at ρ̄_d: (K_d Λ)_xx = Ω_c² m_t for the paper's gains
    out["feedback_stiffness_N_per_m"] = float((g.K_d @ g.Lambda)[0, 0])
    return out


def static_tip_compliance(arm=None) -> dict:
    """Diagonal of the tip compliance J_e K_ee⁻¹ J_eᵀ at θ = 0, q_e = 0 (m/N and rad/(N m))."""
    from .arm import srms

    arm = arm or srms(payload=Payload.paper())
    _, Je = arm.tip_jacobians(np.zeros(arm.nq))
    K = arm.stiffness[arm.n_joints:, arm.n_joints:]
    Cm = Je @ np.linalg.solve(K, Je.T)
    return _per_coord(np.diag(Cm))


# ============================================================================ reproduce
#: relative cost of the runs of :func:`reproduce` (wall s at rtol 1e-6, this machine), to
#: schedule the longest first; unknown names count 1
_COST_HINT = {"fixed_eq30_as_printed": 2.6, "fixed_true_jacobian": 2.6, "adaptive_375kg": 1.6, "pd_15000kg": 1.0,
              "adaptive_15000kg": 0.8, "fixed_15000kg": 0.7, "adaptive_1500kg": 0.5, "fixed_rigid_arm": 0.1}


def _worker(name: str, controller: str, mass: float, t_final: float, out_dir: str, queue=None) -> dict:
    """Run and write one case or diagnostic (in a worker process); returns its summary."""
    last = [0.0]

    def cb(t):
        if queue is not None and t - last[0] >= 0.05:
            queue.put((name, float(t)))
            last[0] = float(t)

    if controller == "diagnostic":
        res = run_diagnostic(name, t_final=t_final, progress_callback=cb)
    else:
        res = run_case(controller, payload_mass=mass, t_final=t_final, name=name, progress_callback=cb)
    files = write_case(res, out_dir, ("diag_" if controller == "diagnostic" else "") + name)
    if queue is not None:
        queue.put((name, float(t_final)))
    summ = case_summary(res)
    if controller == "diagnostic":
        summ["description"] = DIAGNOSTICS[name]
    return dict(name=name, files=files, summary=summ, diagnostic=controller == "diagnostic")


def _figure_worker(key: str, npz: dict, out_dir: str) -> str:
    """Draw figure ``key`` of :func:`flexpin.plots.paper_figures` from its runs' result files
    (in a worker process of :func:`reproduce`); returns the PNG's path."""
    from . import plots
    from .results import load_result

    return str(plots.paper_figure(key, {n: load_result(p) for n, p in npz.items()}, out_dir))


def _summary_parts(outs: list, diagnostics: bool) -> tuple[dict, dict]:
    """(the paper cases' results by name, the summary without files and timings) of the worker
    outputs of :func:`reproduce`."""
    from .results import load_result

    results = {o["name"]: load_result(o["files"]["npz"]) for o in outs if not o["diagnostic"]}
    summary = summarize(results)
    if diagnostics:
        summary["diagnostics"] = {o["name"]: o["summary"] for o in outs if o["diagnostic"]}
        summary["static_tip_compliance_theta0"] = static_tip_compliance()
        if "fixed_15000kg" in results:
            summary["feedforward_wrench_error"] = feedforward_wrench_error(results["fixed_15000kg"])
    return results, summary


def reproduce(out_dir, *, t_final: float = 30.0, jobs: int = 2, progress: bool = True,
              cases=PAPER_CASES, diagnostics: bool = True) -> dict:
    """The paper's §4 end to end: runs, files, summary.json, Figs. 4–8 and report.md.

    Parameters
    ----------
    out_dir : path
        Output folder (created).
    t_final : float
        End of every run (s).
    jobs : int
        Worker processes (independent cases run in parallel; 1 = in this process).
    progress : bool
        tqdm bar of the total simulated time.
    cases : sequence of (name, controller, payload mass)
        :data:`PAPER_CASES` by default.
    diagnostics : bool
        Also run :data:`DIAGNOSTICS` (files ``diag_*``), used by the report's explanation.

    Returns
    -------
    dict
        The summary (also written to ``summary.json``) with ``files`` (every file written) and
        ``wall_s``.
    """
    import concurrent.futures as cf

    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise InputError(f"--out: {out} exists and is not a folder")
    t_final = _positive(t_final, "--t-final", "seconds", "s")
    if not isinstance(jobs, (int, np.integer)) or jobs < 1:
        raise InputError(f"--jobs: must be an integer >= 1, got {jobs!r}")
    out.mkdir(parents=True, exist_ok=True)
    wall0 = time.perf_counter()
    tasks = list(cases)
    if diagnostics:
        tasks += [(k, "diagnostic", 15000.0) for k in DIAGNOSTICS]
    listed = {c[0]: i for i, c in enumerate(tasks)}
    # longest first (measured wall times), so that the two workers finish together
    tasks.sort(key=lambda c: -_COST_HINT.get(c[0], 1.0))
    done_t = {c[0]: 0.0 for c in tasks}
    state = {"bar": None, "drawn": 0.0}

    def make_bar():
        if progress:
            tqdm = _tqdm()
            state["bar"] = tqdm(total=round(len(tasks) * t_final, 3), desc="reproduce", unit="s",
                                bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} sim-s "
                                           "[{elapsed}<{remaining}]{postfix}")

    def advance(name, t):
        bar = state["bar"]
        t = min(float(t), t_final)
        if t > done_t[name]:
            done_t[name] = t
            if bar is not None:
                bar.n = min(round(sum(done_t.values()), 3), bar.total)
                bar.set_postfix_str(name, refresh=False)
                # redraw at most 4 times a second (and at the end): refresh() bypasses tqdm's own
                # rate limit, and the workers report every 1 % of each run
                now = time.monotonic()
                if now - state["drawn"] >= 0.25 or bar.n >= bar.total:
                    state["drawn"] = now
                    bar.refresh()

    from . import plots, report

    outs, fig_futs = [], None
    try:
        if jobs == 1:
            class _Q:
                def put(self, item):
                    advance(*item)
            make_bar()
            for name, ctl, m in tasks:
                outs.append(_worker(name, ctl, m, t_final, str(out), _Q()))
        else:
            import multiprocessing as mp

            # fork (Linux): workers inherit the imported modules, and no __main__ guard is needed;
            # everything is forked before the progress bar (and its thread) exists
            method = "fork" if "fork" in mp.get_all_start_methods() else "spawn"
            ctx = mp.get_context(method)
            mgr = ctx.Manager()
            ex = cf.ProcessPoolExecutor(max_workers=int(jobs), mp_context=ctx)
            try:
                q = mgr.Queue()
                futs = [ex.submit(_worker, name, ctl, m, t_final, str(out), q) for name, ctl, m in tasks]
                make_bar()
                pending = set(futs)
                while pending:
                    _, pending = cf.wait(pending, timeout=0.2)
                    while not q.empty():
                        advance(*q.get_nowait())
                while not q.empty():
                    advance(*q.get_nowait())
                outs = sorted((f.result() for f in futs), key=lambda o: listed[o["name"]])   # cases' order
                # the figures too, one per task (matplotlib's drawing is most of their 4 s)
                npz = {o["name"]: o["files"]["npz"] for o in outs if not o["diagnostic"]}
                fig_futs = {key: ex.submit(_figure_worker, key, {n: npz[n] for n in plots.paper_figure_runs(key, npz)},
                                           str(out))
                            for key in plots._PAPER_FIGURES if plots.paper_figure_runs(key, npz)}
                summary_parts = _summary_parts(outs, diagnostics)    # (meanwhile, in this process)
                figs = {key: Path(f.result()) for key, f in fig_futs.items()}
            finally:
                ex.shutdown(wait=True, cancel_futures=True)
                mgr.shutdown()
    finally:
        if state["bar"] is not None:
            state["bar"].close()
    if fig_futs is None:   # jobs == 1: the figures in this process
        outs.sort(key=lambda o: listed[o["name"]])   # back to the order the cases were given in
        summary_parts = _summary_parts(outs, diagnostics)
        figs = plots.paper_figures(summary_parts[0], out)
    summary = summary_parts[1]
    files = [f for o in outs for f in o["files"].values()]
    files += [str(p) for p in figs.values()]
    summary["figures"] = {k: Path(p).name for k, p in figs.items()}
    summary["wall_s"] = time.perf_counter() - wall0
    summary["jobs"] = int(jobs)
    summary["t_final"] = t_final
    summary["files"] = sorted(Path(f).name for f in files) + ["summary.json", "report.md", "report.html"]
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=2, default=_jsonable))
    atomic_write_text(out / "report.md", md := report.render(summary))
    from .viz_report import write_report_html   # report.md + figures inline + a replay of each paper run
    runs = {o["name"]: o["files"]["npz"] for o in outs if not o["diagnostic"]}
    replays = {Path(p).name: [runs[n] for n in plots.paper_figure_runs(k, runs)] for k, p in figs.items()}
    write_report_html(out / "report.html", md, out, replays)
    return summary


def unstable_unexpected(summary: dict) -> list[str]:
    """Runs that went unstable although the paper reports them stable (everything but 375 kg)."""
    bad = []
    for k, c in summary.get("cases", {}).items():
        expected_unstable = c.get("controller") == "adaptive" and c.get("payload_mass") == 375.0
        if c["verdict"] != "stable" and not expected_unstable:
            bad.append(k)
    return bad


# ============================================================================ CLI
def _cli_reproduce(args) -> int:
    s = reproduce(args.out, t_final=args.t_final, jobs=args.jobs, progress=not args.quiet,
                  diagnostics=not args.no_diagnostics)
    print(f"flexpin reproduce: wrote {len(s['files'])} files to {args.out} in {s['wall_s']:.1f} s")
    for k, c in s["cases"].items():
        rp = c.get("rms_position") or {}
        extra = "" if c["verdict"] == "stable" else f" at t = {c['diverged_at']:.3g} s ({c['message']})"
        print(f"  {k:>18}: {c['verdict']}{extra}; RMS position error x/y/z "
              + " ".join(f"{rp.get(x, float('nan')):.3g}" for x in COORDS[:3]) + " m")
    bad = unstable_unexpected(s)
    if bad:
        print(f"flexpin reproduce: unstable although the paper reports them stable: {', '.join(bad)}")
        return 1
    return 0


def add_cli(sub) -> None:
    """Register ``flexpin reproduce``."""
    p = sub.add_parser("reproduce", help="run the paper's §4 (3 controllers, payload sweep) and write files, "
                                         "figures and report.md",
                       description="Runs PD, fixed-parameter and adaptive control at 15 000 kg and the adaptive "
                                   "law at 1 500 and 375 kg on the exact truth model; writes per-run .npz/.csv, "
                                   "summary.json, Figs. 4-8 (PNG) and report.md. Exit code 0 when every run the "
                                   "paper reports stable is stable (375 kg is expected to diverge), 1 otherwise, "
                                   "2 on bad input.")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--t-final", type=float, default=30.0, help="end of every run (s), default 30")
    p.add_argument("--jobs", type=int, default=2, help="parallel worker processes (default 2)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--no-diagnostics", action="store_true",
                   help="skip the three diagnostic runs that report.md uses to explain the deviations from "
                        "the paper (true flexible Jacobian, eq. (30) as printed, rigid arm)")
    p.set_defaults(func=_cli_reproduce)
