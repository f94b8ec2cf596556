"""report.md states a finding only when the numbers say it: the same summary with the numbers on
either side of each criterion gives the two opposite sentences."""

from __future__ import annotations

from flexpin.experiment import report

C = ("x", "y", "z", "psi1", "psi2", "psi3")


def _summary(pd_fixed: float, fixed_adaptive: float, stable_1500: bool, tj_gain: float, rigid_frac: float) -> dict:
    one = {c: 1.0 for c in C}
    fx = dict(
        verdict="stable",
        rms_position={c: 0.2 for c in C},
        max_position={c: 0.5 for c in C},
        max_tip_deflection={c: 1.5 for c in C},
        max_mu_tip_offset={c: 0.015 for c in C},
        late_max_position_error=0.3,
    )
    ad = dict(verdict="stable", late_max_position_error=0.02, t_mass_estimate_half=3.0, t_peak_position_error=9.0)
    return dict(
        cases={
            "fixed_15000kg": fx,
            "adaptive_15000kg": ad,
            "adaptive_1500kg": dict(verdict="stable" if stable_1500 else "unstable"),
            "adaptive_375kg": dict(verdict="unstable", diverged_at=18.8, message="estimates diverged"),
        },
        ratios={
            "pd_over_fixed_rms_position": {c: pd_fixed for c in C},
            "fixed_over_adaptive_rms_position": {c: fixed_adaptive for c in C},
        },
        diagnostics={
            "fixed_true_jacobian": dict(rms_position={c: 0.2 / tj_gain for c in C}),
            "fixed_rigid_arm": dict(rms_position={c: 0.2 * rigid_frac for c in C}),
        },
        claims={},
        one=one,
    )


def _text(**kw) -> str:
    return "\n".join(report._explanation(_summary(**kw)))


def test_feedforward_sentence_follows_the_ratio():
    lo = _text(pd_fixed=3.0, fixed_adaptive=1.2, stable_1500=True, tj_gain=5.0, rigid_frac=0.1)
    hi = _text(pd_fixed=12.0, fixed_adaptive=4.0, stable_1500=True, tj_gain=5.0, rigid_frac=0.1)
    assert "but not by 10× in all" in lo and "no longer small" in lo
    assert "As the paper claims" in hi and "no longer small" not in hi
    assert "As the paper finds, the adaptive law is about 4× better" in hi
    assert "below the paper's" in lo


def test_diagnostic_sentences_follow_the_numbers():
    good = _text(pd_fixed=3.0, fixed_adaptive=1.2, stable_1500=True, tj_gain=5.0, rigid_frac=0.1)
    bad = _text(pd_fixed=3.0, fixed_adaptive=1.2, stable_1500=False, tj_gain=1.1, rigid_frac=0.8)
    assert "The diagnostics confirm it" in good and "costs little" in good
    assert "The diagnostics do not confirm it" in bad and "costs a comparable part" in bad
    assert "As in the paper, the adaptive law is stable at 1 500 kg" in good
    assert "Unlike the paper at 1 500 kg, the adaptive law is unstable" in bad
