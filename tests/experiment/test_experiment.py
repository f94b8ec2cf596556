"""The experiment: run_case/write_case files, summaries, divergence reporting, reproduce + CLI."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

import flexpin
from flexpin import experiment as E
from flexpin.cli import main
from flexpin.errors import InputError
from flexpin.sim.result import load_result


@pytest.fixture(scope="module")
def short_adaptive():
    return E.run_case("adaptive", t_final=1.0, dt_out=0.02)


def test_run_case_short_horizon(short_adaptive):
    r = short_adaptive
    assert r.status == "ok", r.message
    n = len(r.t)
    np.testing.assert_allclose(r.t[-1], 1.0)
    for k in ("rho_d", "rho_dot_d", "tip_error", "tip_rate_error", "rho_tilde_mu", "s_mu", "tip_deflection"):
        assert r.extra[k].shape == (n, 6), k
    assert r.extra["a_hat"].shape == (n, 10)
    np.testing.assert_allclose(r.extra["a_hat"], r.z)
    np.testing.assert_allclose(r.extra["tip_error"], r.tip_pose - r.extra["rho_d"], atol=1e-12)
    m = r.meta
    assert m["controller"] == "adaptive" and m["stability"] == "stable" and m["diverged_at"] is None
    assert m["arm"]["preset"] == "srms" and m["payload"]["m_t"] == 15000.0
    assert m["gains"]["mu"] == 0.99 and len(m["gains"]["Gamma_diag"]) == 10
    # the prescribed path starts at rest: the first errors are zero, then grow smoothly
    np.testing.assert_allclose(r.extra["tip_error"][0], 0.0, atol=1e-12)
    assert 1e-5 < np.abs(r.extra["tip_error"][-1]).max() < 0.05


def test_write_case_files_complete_and_loadable(short_adaptive, tmp_path):
    r = short_adaptive
    files = E.write_case(r, tmp_path, "adaptive_short")
    assert set(files) == {"npz", "csv"}
    back = load_result(files["npz"])
    for k in ("t", "q", "v", "z", "tau", "tip_pose", "tip_velocity"):
        np.testing.assert_array_equal(getattr(back, k), getattr(r, k))
    for k, v in r.extra.items():
        np.testing.assert_array_equal(back.extra[k], v)
    assert back.meta["gains"]["K_d"] == r.meta["gains"]["K_d"]
    arm2 = flexpin.arm_from_description(back.meta["arm"])
    assert arm2.nq == 18 and arm2.payload.mass == 15000.0
    with open(files["csv"]) as f:
        rows = list(csv.reader(f))
    assert rows[0][0] == "t_s" and len(rows[0]) == 13 and rows[0][1] == "e_x_m"
    assert len(rows) == len(r.t) + 1
    np.testing.assert_allclose(np.array(rows[1:], float)[:, 1:7], r.extra["tip_error"], rtol=1e-8, atol=1e-15)
    assert not list(tmp_path.glob(".*tmp"))  # atomic: no temporary left behind


def test_summary_of_short_runs(short_adaptive):
    pd = E.run_case("pd", t_final=0.5, dt_out=0.05)
    fx = E.run_case("fixed", t_final=0.5, dt_out=0.05)
    s = E.summarize({"pd_15000kg": pd, "fixed_15000kg": fx, "adaptive_15000kg": short_adaptive})
    c = s["cases"]["pd_15000kg"]
    e = pd.extra["tip_error"]
    np.testing.assert_allclose([c["rms_position"][k] for k in E.COORDS], np.sqrt((e**2).mean(axis=0)))
    np.testing.assert_allclose([c["max_position"][k] for k in E.COORDS], np.abs(e).max(axis=0))
    r = s["ratios"]["pd_over_fixed_rms_position"]
    assert r["y"] == pytest.approx(c["rms_position"]["y"] / s["cases"]["fixed_15000kg"]["rms_position"]["y"])
    assert s["claims"]["fixed_vs_pd"]["holds"] in (True, False)
    assert "a_hat_final_relative_error" in s["cases"]["adaptive_15000kg"]
    json.dumps(s, default=str)


def test_divergence_is_reported_not_raised():
    """An adaptive run that blows up stops cleanly with status diverged and the time."""
    pl = flexpin.Payload.paper().scaled(1500.0)
    arm = flexpin.srms(flexible=False, payload=pl)
    a0 = np.full(10, 1e3) * np.array([pl.mass] + [pl.first_moment[0]] * 3 + [pl.inertia[1, 1]] * 6)
    r = E.run_case("adaptive", arm=arm, t_final=2.0, a_hat0=a0, dt_out=0.05)
    assert r.status == "diverged"
    assert "parameter estimate" in r.message and "diverged at t =" in r.message
    assert r.meta["stability"] == "unstable" and r.meta["diverged_at"] == r.t_end
    s = E.case_summary(r)
    assert s["verdict"] == "unstable"


def test_run_case_bad_input():
    with pytest.raises(InputError, match="controller"):
        E.run_case("lqr", t_final=0.1)
    with pytest.raises(InputError, match="payload_mass"):
        E.run_case("pd", payload_mass=-1.0, t_final=0.1)
    with pytest.raises(InputError, match="a_hat0"):
        E.run_case("pd", a_hat0=np.zeros(10), t_final=0.1)
    with pytest.raises(InputError, match="gains.Kd"):
        E.run_case("pd", gains={"Kd": 1.0}, t_final=0.1)
    with pytest.raises(InputError, match="t_final"):
        E.run_case("pd", t_final=0.0)
    arm = flexpin.srms(flexible=False, payload=flexpin.Payload.paper())
    with pytest.raises(InputError, match="payload"):
        E.run_case("pd", arm=arm, payload_mass=1500.0, t_final=0.1)
    with pytest.raises(InputError, match="name"):
        E.write_case(E.run_case("pd", arm=arm, t_final=0.05), "/tmp", "a/b")


def test_payload_mass_scaling_and_design_payload():
    r = E.run_case("fixed", payload_mass=1500.0, t_final=0.05, dt_out=0.05, gains={"design_payload_mass": 15000.0})
    assert r.meta["payload"]["m_t"] == 1500.0 and r.meta["payload"]["c_x"] == pytest.approx(7500.0)
    assert r.meta["design_payload"]["m_t"] == 15000.0


def test_reproduce_tiny(tmp_path):
    """reproduce on a 0.2 s horizon, in this process: every file, the summary and the report."""
    s = E.reproduce(tmp_path, t_final=0.2, jobs=1, progress=False, analysis=False)
    names = {p.name for p in tmp_path.iterdir()}
    for name, _, _ in E.PAPER_CASES:
        assert f"{name}.npz" in names and f"{name}_errors.csv" in names
    for k in E.DIAGNOSTICS:
        assert f"diag_{k}.npz" in names
    for f in (
        "fig4_pd_position_errors.png",
        "fig5_pd_rate_errors.png",
        "fig6_position_errors.png",
        "fig7_rate_errors.png",
        "fig8_parameter_estimates.png",
        "fig_sweep_adaptive.png",
        "summary.json",
        "report.md",
    ):
        assert f in names, f
        assert (tmp_path / f).stat().st_size > 1000
    js = json.loads((tmp_path / "summary.json").read_text())
    assert set(js["cases"]) == {c[0] for c in E.PAPER_CASES}
    assert set(js["diagnostics"]) == set(E.DIAGNOSTICS)
    rep = (tmp_path / "report.md").read_text()
    assert "fig6_position_errors.png" in rep and "| `fixed_15000kg` |" in rep
    assert s["cases"]["pd_15000kg"]["verdict"] == "stable"


def test_cli_reproduce_parallel(tmp_path, capsys):
    """``flexpin reproduce`` with two worker processes on a tiny horizon; exit code 0."""
    code = main(["reproduce", "--out", str(tmp_path), "--t-final", "0.1", "--jobs", "2", "--quiet", "--no-analysis"])
    assert code == 0
    out = capsys.readouterr().out
    assert "pd_15000kg: stable" in out
    assert "## Passivity and modes" not in (tmp_path / "report.md").read_text()
    assert not any(p.name.startswith("analysis_") for p in tmp_path.iterdir())
    # the workers take the longest runs first; the summary keeps the paper's order
    js = json.loads((tmp_path / "summary.json").read_text())
    assert list(js["cases"]) == [c[0] for c in E.PAPER_CASES]
    lines = [ln.strip().split(":")[0] for ln in out.splitlines() if ln.startswith("  ")]
    assert lines[: len(E.PAPER_CASES)] == [c[0] for c in E.PAPER_CASES]


def test_reproduce_without_diagnostics(tmp_path):
    s = E.reproduce(tmp_path, t_final=0.1, jobs=1, progress=False, diagnostics=False, analysis=False)
    assert "diagnostics" not in s
    assert not any(p.name.startswith("diag_") for p in tmp_path.iterdir())
    assert "--no-diagnostics" in (tmp_path / "report.md").read_text()


def test_cli_reproduce_bad_input(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    assert main(["reproduce", "--out", str(f), "--t-final", "0.1", "--quiet"]) == 2
    assert "--out" in capsys.readouterr().err
    assert main(["reproduce", "--out", str(tmp_path / "d"), "--t-final", "-1", "--quiet"]) == 2
    assert main(["reproduce", "--out", str(tmp_path / "d"), "--jobs", "0", "--quiet"]) == 2


def test_feedforward_wrench_error_vanishes_on_rigid_arm():
    """On the rigid SRMS Ĵ_θ(θ, q_e) = Ĵ_θ(θ, 0): the feed-forward wrench is exactly W a."""
    arm = flexpin.srms(flexible=False, payload=flexpin.Payload.paper())
    r = E.run_case("fixed", arm=arm, t_final=3.0, dt_out=0.1)
    fw = E.feedforward_wrench_error(r, every=1, max_cond=1e9)
    assert fw is not None and fw["samples"] > 10
    assert fw["force"]["max_relative"] < 1e-9 and fw["moment"]["max_relative"] < 1e-9
    assert fw["feedback_stiffness_N_per_m"] == pytest.approx(15000.0)


def test_cli_reproduce_no_diagnostics_flag(tmp_path, capsys):
    assert (
        main(
            [
                "reproduce",
                "--out",
                str(tmp_path),
                "--t-final",
                "0.1",
                "--jobs",
                "1",
                "--quiet",
                "--no-diagnostics",
                "--no-analysis",
            ]
        )
        == 0
    )
    assert not any(p.name.startswith("diag_") for p in tmp_path.iterdir())


# ---------------------------------------------------------------- the "Passivity and modes" section
def _section(report_md: str) -> str:
    assert report_md.count("## Passivity and modes") == 1
    return report_md.split("## Passivity and modes", 1)[1]


def _check_section(sec: str, pm: dict) -> None:
    """Every bullet of the section carries numbers, and they are the summary's, formatted."""
    from flexpin.experiment.passivity_report import FIGURES

    masses = pm["masses"]
    bullets = [ln for ln in sec.splitlines() if ln.startswith("- ")]
    assert len(bullets) == 4 * len(masses) + 1
    assert all(any(ch.isdigit() for ch in b) for b in bullets)
    for m in masses:
        d = pm[f"{m:g}"]
        n = len(d["t"])
        assert (
            f"- {m:g} kg: {d['n_rigid']} zero-frequency rigid modes with the joints free and the first elastic "
            f"mode at {d['w1']:.4g} rad/s"
        ) in sec
        assert f"tip moves by {min(d['clamp']):.3g}–{max(d['clamp']):.3g}" in sec
        ms, mp, i99 = (np.array(d[k], dtype=float) for k in ("mu_star", "mu_practical", "index99"))
        assert (
            f"- {m:g} kg: the μ-tip map is passive only for μ ≤ μ* = {np.nanmin(ms):.3g} … {np.nanmax(ms):.3g} "
            f"along the path (modal damping 0.01; {d['mu_star_fine']:.3g} at θ(T) with 0.001)"
        ) in sec
        assert (
            f"index at μ = 0.99 is {i99.min():.3g} at worst ({i99.max():.3g} at best), "
            f"at μ = 0.5 {min(d['index50']):.3g}." in sec
        )
        assert f"for μ ≤ {np.nanmin(mp):.3g} on the whole path ({np.nanmax(mp):.3g} at the most" in sec
        for law, label in (
            ("fixed_0.99", "fixed μ = 0.99"),
            ("fixed_1", "fixed μ = 1"),
            ("adaptive_a", "adaptive (â = a)"),
            ("adaptive_0", "adaptive (â = 0)"),
        ):
            r = np.array(d["cl_max_real"][law])
            assert f"{label} in [{r.min():.3g}, {r.max():.3g}], positive at {int(np.sum(r > 1e-6))} " in sec
            assert f"of {n} times, {r[-1]:.3g} at rest (t = T)" in sec
        ol = np.array(d["open_loop"])
        assert f"the uncontrolled arm about the same reference: [{ol.min():.3g}, {ol.max():.3g}]." in sec
    first, last = pm[f"{masses[0]:g}"], pm[f"{masses[-1]:g}"]
    assert (f"the worst index at μ = 0.99 goes from {min(first['index99']):.3g} to {min(last['index99']):.3g}") in sec
    for f in FIGURES:
        assert f"]({f})" in sec


def test_reproduce_writes_the_passivity_section(tmp_path):
    """The default reproduce (two workers; 0.1 s runs) appends the section, generated from numbers
    that are themselves checked here against the analysis functions."""
    from flexpin.analysis import modes, passivity
    from flexpin.experiment.passivity_report import FIGURES, MASSES, N_CONFIGS

    s = E.reproduce(tmp_path, t_final=0.1, jobs=2, progress=False, diagnostics=False)
    for f in FIGURES:
        assert (tmp_path / f).stat().st_size > 1000, f
        assert f in s["files"]
    pm = json.loads((tmp_path / "summary.json").read_text())["passivity_and_modes"]
    assert pm["masses"] == list(MASSES) and len(pm["15000"]["t"]) == N_CONFIGS
    _check_section(_section((tmp_path / "report.md").read_text()), pm)
    # the numbers: the first elastic frequency and μ* at θ(T), recomputed (μ* to rtol of itself)
    arm = flexpin.srms(payload=flexpin.Payload.paper())
    q = np.r_[np.full(6, 0.4), np.zeros(arm.n_modes)]
    md = modes(arm, q)
    d = pm["15000"]
    assert d["w1"] == pytest.approx(md.frequencies[6], rel=1e-9)
    ms = d["mu_star"][-1]
    assert passivity(arm, q, ms).passive and not passivity(arm, q, ms * (1 + d["rtol"]) * 1.0001).passive


def test_reproduce_section_in_process(tmp_path, monkeypatch):
    """jobs = 1: the section computed in this process (one payload, two configurations: fast)."""
    from flexpin.experiment import passivity_report as PR

    monkeypatch.setattr(PR, "MASSES", (15000.0,))
    monkeypatch.setattr(PR, "N_CONFIGS", 2)
    s = E.reproduce(tmp_path, t_final=0.1, jobs=1, progress=False, diagnostics=False)
    assert all((tmp_path / f).is_file() and f in s["files"] for f in PR.FIGURES)
    _check_section(_section((tmp_path / "report.md").read_text()), s["passivity_and_modes"])
