"""The three studies of uncertain payloads (``flexpin study``), each a packaged sweep scenario, and
the numbers their report is written from:

* **boundary** (``payload-boundary``): the payload mass below which the adaptive law diverges,
  by bisection to 25 kg, with the paper's gains, μ = 0.95 and Ω_c = 0.5;
* **stiffness** (``boom-stiffness``): PD/fixed and fixed/adaptive RMS ratios with both booms'
  EI, EA, GJ multiplied by 1…100, against the largest elastic tip displacement;
* **montecarlo** (``payload-montecarlo``): 200 adaptive runs with m_t, c_t, J_t within ±50 %.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np

from ..experiment.cases import COORDS
from ..experiment.summary import ratio_claims
from ..sim.files import _jsonable, atomic_write_text
from .sweeping import sweep

__all__ = ["STUDIES", "run_studies", "boundary_numbers", "stiffness_numbers", "montecarlo_numbers"]

#: study name -> packaged scenario
STUDIES = {"boundary": "payload-boundary", "stiffness": "boom-stiffness", "montecarlo": "payload-montecarlo"}


def boundary_numbers(res) -> dict:
    """Per case: the bracket of the search, its runs (value, verdict, divergence time)."""
    out = {}
    t = res.table
    for case, b in res.search.items():
        sub = t[t["case"] == case].sort_values("payload.mass")
        out[case] = dict(
            b,
            points=[
                dict(mass=float(r["payload.mass"]), verdict=r["verdict"], diverged_at=_num(r["diverged_at"]))
                for _, r in sub.iterrows()
            ],
        )
    return out


def _num(v):
    v = float(v)
    return None if not math.isfinite(v) else v


def stiffness_numbers(df) -> dict:
    """Per stiffness multiplier: RMS per coordinate of each law, the PD/fixed and fixed/adaptive
    ratios, the paper's two claims checked on them, and the largest elastic tip displacement."""
    rows = {}
    for k in sorted(df["robot.stiffness"].unique()):
        sub = df[df["robot.stiffness"] == k]
        laws = {r["controller.kind"]: r for _, r in sub.iterrows()}
        if not {"pd", "fixed", "adaptive"} <= set(laws):
            continue
        rms = {law: {c: float(laws[law][f"rms_{c}"]) for c in COORDS} for law in laws}
        ratios = {
            "pd_over_fixed_rms_position": {c: rms["pd"][c] / rms["fixed"][c] for c in COORDS},
            "fixed_over_adaptive_rms_position": {c: rms["fixed"][c] / rms["adaptive"][c] for c in COORDS},
        }
        claims = ratio_claims(ratios)
        rows[float(k)] = dict(
            multiplier=float(k),
            verdicts={law: laws[law]["verdict"] for law in laws},
            rms=rms,
            ratios=ratios,
            pd_over_fixed_min=claims["fixed_vs_pd"]["min_ratio"],
            fixed_over_adaptive_geomean=claims["adaptive_vs_fixed"]["geometric_mean"],
            fixed_vs_pd_holds=claims["fixed_vs_pd"]["holds"],
            adaptive_vs_fixed_holds=claims["adaptive_vs_fixed"]["holds"],
            max_tip_deflection={law: float(laws[law]["max_tip_deflection"]) for law in laws},
            all_stable=all(laws[law]["verdict"] == "stable" for law in laws),
        )
    return dict(
        rows=list(rows.values()),
        criteria=dict(
            fixed_vs_pd=ratio_claims({"pd_over_fixed_rms_position": {c: 1.0 for c in COORDS}})["fixed_vs_pd"][
                "criterion"
            ],
            adaptive_vs_fixed=ratio_claims({"fixed_over_adaptive_rms_position": {c: 1.0 for c in COORDS}})[
                "adaptive_vs_fixed"
            ]["criterion"],
        ),
    )


def montecarlo_numbers(df) -> dict:
    """Fraction stable, RMS distribution of the stable runs, the worst runs, and the factors of
    the unstable ones."""
    n = len(df)
    st = df[df["verdict"] == "stable"]
    fac = [c for c in df.columns if c.endswith(":scale")]
    rp = st["rms_position"].to_numpy(dtype=float)
    out = dict(
        runs=n,
        stable=int(len(st)),
        unstable=int((df["verdict"] == "unstable").sum()),
        failed=int((df["verdict"] == "failed").sum()),
        fraction_stable=len(st) / n if n else math.nan,
        factors=fac,
        attempts_mean=float(df["attempts"].mean()) if n else math.nan,
    )
    if len(st):
        q = np.percentile(rp, [0, 5, 50, 95, 100])
        out["rms_position_percentiles"] = dict(zip(("min", "p5", "median", "p95", "max"), map(float, q)))
        out["rms_percentiles"] = {
            c: dict(zip(("p5", "median", "p95"), map(float, np.percentile(st[f"rms_{c}"], [5, 50, 95]))))
            for c in COORDS
        }
        w = st.loc[st["rms_position"].idxmax()]
        out["worst_stable"] = _mc_run(w, fac)
    bad = df[df["verdict"] != "stable"]
    out["unstable_runs"] = [_mc_run(r, fac) for _, r in bad.sort_values("run_id").iterrows()]
    if len(bad) and fac:
        out["unstable_factor_ranges"] = {f: [float(bad[f].min()), float(bad[f].max())] for f in fac}
        out["stable_factor_ranges"] = {f: [float(st[f].min()), float(st[f].max())] for f in fac} if len(st) else {}
    if "applied.m_t" in df.columns and len(st):
        out["smallest_stable_mass"] = float(st["applied.m_t"].min())
        if len(bad):
            out["largest_unstable_mass"] = float(bad["applied.m_t"].max())
    return out


def _mc_run(r, fac) -> dict:
    d = dict(run_id=r["run_id"], seed=int(r["seed"]), verdict=r["verdict"], rms_position=_num(r["rms_position"]))
    d.update({f: float(r[f]) for f in fac})
    d["diverged_at"] = _num(r["diverged_at"])
    if "applied.m_t" in r:
        d["m_t"] = float(r["applied.m_t"])
    return d


def run_studies(
    out,
    *,
    only=None,
    workers: int | None = None,
    scheduler: str | None = None,
    client=None,
    runs: int | None = None,
    t_final: float | None = None,
    resume: bool = False,
    progress: bool = True,
) -> Path:
    """Run the studies into ``out/<study>/`` and write ``out/study.json`` and ``out/report.md``.

    Parameters
    ----------
    out : path
    only : list of str, optional
        A subset of :data:`STUDIES` (default: all three).
    workers, scheduler, client, t_final, resume, progress
        As for :func:`flexpin.sweep`.
    runs : int, optional
        Keep the first N Monte-Carlo draws (the other studies are not affected).

    Returns
    -------
    Path
        ``out/report.md``.
    """
    from .study_report import render_studies, stiffness_figure

    out = Path(out).expanduser()
    names = list(STUDIES) if not only else list(only)
    kw = dict(workers=workers, scheduler=scheduler, client=client, t_final=t_final, resume=resume, progress=progress)
    data: dict = {"t_final": t_final, "studies": {}}
    for name in names:
        t0 = time.perf_counter()
        res = sweep(STUDIES[name], out / name, runs=runs if name == "montecarlo" else None, **kw)
        if name == "boundary":
            nums = boundary_numbers(res)
        elif name == "stiffness":
            nums = stiffness_numbers(res.table)
            nums["figure"] = stiffness_figure(nums, out / name)
        else:
            nums = montecarlo_numbers(res.table)
        data["studies"][name] = dict(
            numbers=nums,
            scenario=STUDIES[name],
            folder=name,
            wall_s=time.perf_counter() - t0,
            backend=res.backend,
            runs=len(res.table),
            plots=[str(Path(p).relative_to(out)) for p in res.plots],
        )
    atomic_write_text(out / "study.json", json.dumps(data, indent=2, default=_jsonable))
    atomic_write_text(out / "report.md", render_studies(data))
    return out / "report.md"
