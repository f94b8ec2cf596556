"""The studies' report states what the numbers say: synthetic tables on either side of each
criterion give the opposite sentences; the numbers come from the table."""

from __future__ import annotations

import pandas as pd

from flexpin.study.studies import montecarlo_numbers, stiffness_numbers
from flexpin.study.study_report import render_studies

C = ("x", "y", "z", "psi1", "psi2", "psi3")


def _stiffness_table(pd_fixed: dict, fixed_adaptive: dict) -> pd.DataFrame:
    rows = []
    for k in pd_fixed:
        base = 0.01 / k
        for law, rms in (
            ("adaptive", base),
            ("fixed", base * fixed_adaptive[k]),
            ("pd", base * fixed_adaptive[k] * pd_fixed[k]),
        ):
            r = {"controller.kind": law, "robot.stiffness": k, "verdict": "stable", "max_tip_deflection": 1.5 / k}
            r.update({f"rms_{c}": rms for c in C})
            rows.append(r)
    return pd.DataFrame(rows)


def _render(stiff=None, mc=None) -> str:
    studies = {}
    if stiff is not None:
        studies["stiffness"] = dict(numbers=stiff, runs=15, wall_s=1.0, backend="test")
    if mc is not None:
        studies["montecarlo"] = dict(numbers=mc, runs=mc["runs"], wall_s=1.0, backend="test")
    return render_studies({"studies": studies})


def test_stiffness_claims_follow_the_ratios():
    never = stiffness_numbers(_stiffness_table({1.0: 3.0, 10.0: 5.0}, {1.0: 1.2, 10.0: 1.5}))
    later = stiffness_numbers(_stiffness_table({1.0: 3.0, 10.0: 12.0}, {1.0: 1.2, 10.0: 4.0}))
    a, b = _render(never), _render(later)
    assert "The 10× claim (fixed against PD) holds at none" in a and "At no stiffness run do both" in a
    assert "The 10× claim (fixed against PD) first holds at ×10 (smallest ratio 12)" in b
    assert "Both claims hold together from ×10" in b
    assert later["rows"][1]["fixed_over_adaptive_geomean"] == 4.0


def test_montecarlo_fraction_and_worst_case_from_the_table():
    rows = []
    for i in range(10):
        f = 0.5 + 0.1 * i
        r = dict(run_id=f"m-{i:04d}", seed=i, attempts=1, verdict="stable" if f > 0.65 else "unstable")
        r.update(
            {"payload.mass:scale": f, "applied.m_t": 15000 * f, "diverged_at": 20.0 + i if f <= 0.65 else float("nan")}
        )
        r["rms_position"] = 0.01 * f
        r.update({f"rms_{c}": 0.01 * f for c in C})
        rows.append(r)
    n = montecarlo_numbers(pd.DataFrame(rows))
    assert n["fraction_stable"] == 0.8 and n["unstable"] == 2
    text = _render(mc=n)
    assert "8 of 10 runs are stable (80 %), 2 diverge" in text
    assert "Worst case: `m-0000` (seed 0) unstable at t = 20 s" in text
    none_bad = montecarlo_numbers(pd.DataFrame([r for r in rows if r["verdict"] == "stable"]))
    assert "No run diverged" in _render(mc=none_bad)
