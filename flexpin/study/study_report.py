"""``report.md`` of ``flexpin study``: the section "Uncertain payloads at scale", every finding
written from the measured numbers of :mod:`.studies` (a sentence says what the numbers say, and
the other sentence when they say otherwise), and the stiffness figure."""

from __future__ import annotations

import math
from pathlib import Path

__all__ = ["render_studies", "stiffness_figure"]

_HEAD = ("x", "y", "z", "ψ1", "ψ2", "ψ3")
_COORDS = ("x", "y", "z", "psi1", "psi2", "psi3")


def _f(v, digits: int = 3) -> str:
    if v is None:
        return "—"
    if isinstance(v, float) and v != v:
        return "—"
    return f"{v:.{digits}g}"


def _table(rows, head) -> list[str]:
    out = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    return out + ["| " + " | ".join(r) + " |" for r in rows]


def stiffness_figure(nums: dict, out) -> str:
    """``stiffness_ratios.png``: both RMS ratios against the largest elastic tip displacement of
    the fixed-parameter run, one point per multiplier, with the paper's thresholds."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = nums["rows"]
    path = Path(out) / "stiffness_ratios.png"
    if not rows:
        return str(path)
    x = [r["max_tip_deflection"]["fixed"] for r in rows]
    fig, ax = plt.subplots(figsize=(7, 4.2), constrained_layout=True)
    ax.plot(x, [r["pd_over_fixed_min"] for r in rows], "o-", label="PD/fixed, smallest over the 6 coordinates")
    ax.plot(x, [r["fixed_over_adaptive_geomean"] for r in rows], "s-", label="fixed/adaptive, geometric mean")
    for r, xi in zip(rows, x):
        ax.annotate(f"×{r['multiplier']:g}", (xi, r["pd_over_fixed_min"]), textcoords="offset points", xytext=(4, 4))
    ax.axhline(10.0, color="tab:blue", ls=":", label="paper: PD/fixed ≥ 10")
    ax.axhspan(2.5, 6.0, color="tab:orange", alpha=0.15, label="paper: fixed/adaptive ≈ 4 (2.5–6)")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("largest elastic tip displacement |ρ − F(θ)| of the fixed-parameter run (m)")
    ax.set_ylabel("RMS position error ratio")
    ax.set_title("Boom stiffness × 1 … 100 (EI, EA, GJ of both booms)")
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return str(path)


def _boundary(st: dict) -> list[str]:
    L = ["### Stability boundary of the adaptive law", ""]
    nums = st["numbers"]
    L.append(
        "Bisection on the payload mass (the paper's payload scaled linearly, c_t and J_t with m_t) between "
        "375 kg and 1 500 kg on the paper's manoeuvre, the low end halved (up to three times) while both ends "
        "have the same verdict; a run is stable when it reaches t_final without the divergence checks "
        f"stopping it ({st['runs']} runs; this call {_f(st['wall_s'])} s on {st['backend']})."
    )
    L.append("")
    rows = []
    for case, b in nums.items():
        if b.get("found"):
            res = f"stable at {_f(b['stable'], 5)} kg, unstable at {_f(b['unstable'], 5)} kg"
        elif b.get("reason", "").endswith("both ends"):
            ms = [q["mass"] for q in b.get("points", [])]
            res = f"none: {b['low_verdict']} at every mass run ({_f(min(ms), 4)}–{_f(max(ms), 5)} kg)"
        else:
            res = f"not finished ({b.get('reason')})"
        pts = ", ".join(
            f"{_f(p['mass'], 5)}: {p['verdict']}" + (f" ({_f(p['diverged_at'])} s)" if p["diverged_at"] else "")
            for p in b.get("points", [])
        )
        rows.append([f"`{case}`", res, pts])
    L += _table(rows, ["case", "boundary (kg)", "runs: mass (kg): verdict (divergence time)"])
    L.append("")
    found = {c: b for c, b in nums.items() if b.get("found")}
    for case, b in found.items():
        side = "below" if b["unstable"] < b["stable"] else "above"
        L.append(
            f"- `{case}`: the adaptive law diverges {side} {_f(0.5 * (b['stable'] + b['unstable']), 4)} kg "
            f"(± {_f(0.5 * b['width'], 2)} kg); the smallest stable mass found is {_f(b['stable'], 5)} kg."
        )
    for case, b in nums.items():
        if not b.get("found") and b.get("reason", "").endswith("both ends"):
            ms = [q["mass"] for q in b.get("points", [])]
            L.append(
                f"- `{case}`: no boundary found: the adaptive law is {b['low_verdict']} at every payload mass run, "
                f"from {_f(min(ms), 4)} kg to {_f(max(ms), 5)} kg."
            )
    base = found.get("paper-gains")
    for case in ("mu-0.95", "Omega_c-0.5"):
        b = found.get(case)
        if base and b:
            d = b["stable"] - base["stable"]
            if abs(d) <= base["tolerance"]:
                how = "leaves the boundary where it is (within the tolerance)"
            elif d < 0:
                how = f"moves the boundary down by {_f(-d, 3)} kg (smaller payloads stay stable)"
            else:
                how = f"moves the boundary up by {_f(d, 3)} kg (larger payloads are needed)"
            L.append(f"- Changing the gains to `{case}` {how}.")
    L.append("")
    return L


def _stiffness(st: dict) -> list[str]:
    nums = st["numbers"]
    rows = nums["rows"]
    L = ["### Boom stiffness and the paper's accuracy claims", ""]
    L.append(
        "The three laws on the 15 t payload with both booms' EI_y, EI_z, EA and GJ multiplied by the same factor "
        f"({st['runs']} runs; this call {_f(st['wall_s'])} s).  Criteria as in the claims table of `flexpin reproduce`: "
        f"{nums['criteria']['fixed_vs_pd']}; {nums['criteria']['adaptive_vs_fixed']}.  Figure: "
        "`stiffness/stiffness_ratios.png`."
    )
    L.append("")
    t = []
    for r in rows:
        t.append(
            [
                f"×{r['multiplier']:g}",
                _f(r["max_tip_deflection"]["fixed"]),
                _f(r["max_tip_deflection"]["pd"]),
                _f(r["pd_over_fixed_min"]),
                "yes" if r["fixed_vs_pd_holds"] else "no",
                _f(r["fixed_over_adaptive_geomean"]),
                "yes" if r["adaptive_vs_fixed_holds"] else "no",
                ", ".join(f"{k} {v}" for k, v in r["verdicts"].items() if v != "stable") or "all stable",
            ]
        )
    L += _table(
        t,
        [
            "stiffness",
            "max ‖ρ−F(θ)‖ fixed (m)",
            "max ‖ρ−F(θ)‖ PD (m)",
            "PD/fixed (smallest)",
            "≥ 10",
            "fixed/adaptive (geo. mean)",
            "in [2.5, 6]",
            "verdicts",
        ],
    )
    L.append("")
    L.append("PD/fixed and fixed/adaptive RMS position ratios per coordinate:")
    L.append("")
    t = []
    for r in rows:
        a, b = r["ratios"]["pd_over_fixed_rms_position"], r["ratios"]["fixed_over_adaptive_rms_position"]
        t.append([f"×{r['multiplier']:g}", "PD/fixed"] + [_f(a[c]) for c in _COORDS])
        t.append([f"×{r['multiplier']:g}", "fixed/adaptive"] + [_f(b[c]) for c in _COORDS])
    L += _table(t, ["stiffness", "ratio"] + list(_HEAD))
    L.append("")
    if not rows:
        return L + ["No complete set of the three laws was run.", ""]
    first_pd = next((r for r in rows if r["fixed_vs_pd_holds"]), None)
    first_ad = next((r for r in rows if r["adaptive_vs_fixed_holds"]), None)
    r1 = rows[0]
    if first_pd is None:
        L.append(
            f"- The 10× claim (fixed against PD) holds at none of the stiffnesses run: the smallest PD/fixed ratio "
            f"goes from {_f(r1['pd_over_fixed_min'])} at ×{r1['multiplier']:g} to {_f(rows[-1]['pd_over_fixed_min'])} "
            f"at ×{rows[-1]['multiplier']:g}, while the fixed-parameter run's largest elastic tip displacement goes "
            f"from {_f(r1['max_tip_deflection']['fixed'])} m to {_f(rows[-1]['max_tip_deflection']['fixed'])} m."
        )
    else:
        L.append(
            f"- The 10× claim (fixed against PD) first holds at ×{first_pd['multiplier']:g} (smallest ratio "
            f"{_f(first_pd['pd_over_fixed_min'])}), where the fixed-parameter run's largest elastic tip "
            f"displacement is {_f(first_pd['max_tip_deflection']['fixed'])} m "
            f"(×{r1['multiplier']:g}: ratio {_f(r1['pd_over_fixed_min'])}, "
            f"{_f(r1['max_tip_deflection']['fixed'])} m)."
        )
        later = [r for r in rows if r["multiplier"] > first_pd["multiplier"] and not r["fixed_vs_pd_holds"]]
        if later:
            L.append(
                "  It fails again at " + ", ".join(f"×{r['multiplier']:g}" for r in later) + ", so it is not "
                "monotone in the stiffness."
            )
    if first_ad is None:
        L.append(
            "- The 4× claim (adaptive against fixed) holds at none of them: the geometric-mean fixed/adaptive "
            "ratio is "
            + ", ".join(f"{_f(r['fixed_over_adaptive_geomean'])} (×{r['multiplier']:g})" for r in rows)
            + "."
        )
    else:
        L.append(
            f"- The 4× claim (adaptive against fixed) first holds at ×{first_ad['multiplier']:g} (geometric mean "
            f"{_f(first_ad['fixed_over_adaptive_geomean'])}); the ratios are "
            + ", ".join(f"{_f(r['fixed_over_adaptive_geomean'])} (×{r['multiplier']:g})" for r in rows)
            + "."
        )
    both = next((r for r in rows if r["fixed_vs_pd_holds"] and r["adaptive_vs_fixed_holds"]), None)
    if both is not None:
        L.append(
            f"- Both claims hold together from ×{both['multiplier']:g} "
            f"(largest elastic tip displacement {_f(both['max_tip_deflection']['fixed'])} m in the fixed run)."
        )
    else:
        L.append("- At no stiffness run do both claims hold together.")
    norms = {
        law: [math.sqrt(sum(r["rms"][law][c] ** 2 for c in _COORDS[:3])) for r in rows]
        for law in ("pd", "fixed", "adaptive")
    }
    L.append(
        f"- From ×{r1['multiplier']:g} to ×{rows[-1]['multiplier']:g} the RMS position error norm goes from "
        + "; ".join(f"{_f(v[0])} to {_f(v[-1])} m ({law}, ×{_f(v[0] / v[-1], 2)} smaller)" for law, v in norms.items())
        + "."
    )
    incr = all(b["pd_over_fixed_min"] >= a["pd_over_fixed_min"] for a, b in zip(rows, rows[1:]))
    decr_dfl = all(b["max_tip_deflection"]["fixed"] <= a["max_tip_deflection"]["fixed"] for a, b in zip(rows, rows[1:]))
    if incr and decr_dfl:
        L.append(
            "- The smallest PD/fixed ratio grows monotonically as the deflection shrinks, as the explanation of "
            "`flexpin reproduce` (the booms' quasi-static deflection) predicts."
        )
    else:
        L.append(
            "- The smallest PD/fixed ratio does not grow monotonically as the deflection shrinks "
            f"({'ratio' if not incr else 'deflection'} not monotone over the multipliers run)."
        )
    L.append("")
    return L


def _montecarlo(st: dict) -> list[str]:
    n = st["numbers"]
    L = ["### Payload Monte-Carlo", ""]
    L.append(
        f"{n['runs']} runs of the adaptive law on the paper's manoeuvre with the payload's mass, first moment "
        "and inertia each multiplied by an independent factor drawn uniformly in [0.5, 1.5] (a draw that is not a "
        f"physical body is drawn again: {_f(n['attempts_mean'])} draws per run on average); "
        f"this call {_f(st['wall_s'])} s on {st['backend']}.  Plots: `montecarlo/rms_hist.png`, `montecarlo/verdict_*.png`."
    )
    L.append("")
    L.append(
        f"- {n['stable']} of {n['runs']} runs are stable ({_f(100 * n['fraction_stable'], 3)} %), {n['unstable']} "
        f"diverge and {n['failed']} failed."
    )
    q = n.get("rms_position_percentiles")
    if q:
        L.append(
            f"- RMS position error norm of the stable runs: median {_f(q['median'])} m, 5–95 % "
            f"{_f(q['p5'])}–{_f(q['p95'])} m, range {_f(q['min'])}–{_f(q['max'])} m."
        )
        w = n["worst_stable"]
        L.append(
            f"- Worst stable run: `{w['run_id']}` (seed {w['seed']}), RMS position error {_f(w['rms_position'])} m, "
            + ", ".join(f"{k.split(':')[0].split('.')[-1]} ×{_f(v)}" for k, v in w.items() if k.endswith(":scale"))
            + "."
        )
        rows = [[c, _f(v["p5"]), _f(v["median"]), _f(v["p95"])] for c, v in n["rms_percentiles"].items()]
        L.append("")
        L += _table(rows, ["coordinate", "RMS p5", "RMS median", "RMS p95"])
        L.append("")
    bad = n["unstable_runs"]
    if bad:
        worst = min(bad, key=lambda r: r["diverged_at"] if r["diverged_at"] is not None else float("inf"))
        L.append(
            f"- Worst case: `{worst['run_id']}` (seed {worst['seed']}) {worst['verdict']}"
            + (f" at t = {_f(worst['diverged_at'])} s" if worst["diverged_at"] is not None else "")
            + ", "
            + ", ".join(f"{k.split(':')[0].split('.')[-1]} ×{_f(v)}" for k, v in worst.items() if k.endswith(":scale"))
            + (f" (m_t = {_f(worst['m_t'], 5)} kg)" if "m_t" in worst else "")
            + "."
        )
        ur = n.get("unstable_factor_ranges") or {}
        sr = n.get("stable_factor_ranges") or {}
        if ur:
            L.append(
                "- Factors of the runs that are not stable: "
                + "; ".join(f"{k.split(':')[0].split('.')[-1]} {_f(a)}–{_f(b)}" for k, (a, b) in ur.items())
                + (
                    " (stable runs: "
                    + "; ".join(f"{k.split(':')[0].split('.')[-1]} {_f(a)}–{_f(b)}" for k, (a, b) in sr.items())
                    + ")"
                    if sr
                    else ""
                )
                + "."
            )
    else:
        L.append("- No run diverged: within ±50 % on m_t, c_t and J_t the 15 t payload keeps the adaptive law stable.")
    L.append("")
    return L


def render_studies(data: dict) -> str:
    """Markdown of ``flexpin study``'s numbers (``study.json``)."""
    L = ["# flexpin — uncertain payloads at scale", ""]
    L.append(
        "Sweeps of the exact truth model (the SRMS with flexible booms) on the paper's manoeuvre; each run's "
        "record, seed and applied values are in the study's folder (`runs.parquet`, `runs.csv`, "
        "`flexpin.load_sweep(folder)`).  Every statement below is computed from those runs."
        + (f"  All runs end at t = {_f(data['t_final'])} s." if data.get("t_final") else "")
    )
    L.append("")
    L.append("## Uncertain payloads at scale")
    L.append("")
    s = data["studies"]
    if "boundary" in s:
        L += _boundary(s["boundary"])
    if "stiffness" in s:
        L += _stiffness(s["stiffness"])
    if "montecarlo" in s:
        L += _montecarlo(s["montecarlo"])
    return "\n".join(L) + "\n"
