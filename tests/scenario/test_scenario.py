"""Scenario files → typed dataclasses, defaults in code, the run path, the packaged scenarios."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np
import pytest

import flexpin
from flexpin import Payload, load_result
from flexpin.cli import main
from flexpin.errors import InputError
from flexpin.scenario import (
    ControllerSpec,
    PayloadSpec,
    Scenario,
    TrajectorySpec,
    load_scenario,
    packaged_scenarios,
    prepare,
    run,
    scenario_from_args,
    scenario_from_dict,
)
from flexpin.control.waypoints import WaypointTrajectory

import _scenario_fakes as fakes

SRMS_URDF = Path(__file__).resolve().parents[2] / "urdf" / "srms.urdf"


@pytest.fixture
def fake(monkeypatch):
    return fakes.install(monkeypatch)


def _physics(s: Scenario):
    """The fields that decide what is simulated."""
    return (s.t_final, s.robot, s.payload, s.trajectory, s.controller, s.integrator)


# ---------------------------------------------------------------------------- defaults and files
def test_defaults_are_the_papers_run():
    s = Scenario()
    assert s.t_final == 30.0
    assert s.robot.preset == "srms" and [k for k, _ in s.robot.flexible] == ["link2", "link3"]
    p = s.payload.build()
    np.testing.assert_array_equal(p.params, Payload.paper().params)
    assert s.trajectory == TrajectorySpec("cycloid", None, 0.4, 20.0)
    assert s.controller == ControllerSpec("adaptive", 1.0, 0.99)
    assert s.controller.gains() == {"Omega_c": 1.0, "mu": 0.99}  # Λ, K_d, Γ by the paper's formulas
    assert (s.integrator.rtol, s.integrator.dt_out) == (1e-6, 0.01)


def test_packaged_paper_toml_is_the_default():
    assert {"paper", "payload-sweep"} <= set(packaged_scenarios())
    s = load_scenario("paper")
    assert s.name == "paper" and not s.cases
    assert _physics(s) == _physics(Scenario())
    assert s.output.dir == "flexpin-out/paper" and s.output.files == ("npz", "csv")


def test_packaged_sweep_scales_the_payload_linearly():
    s = load_scenario("payload-sweep")
    cases = s.expand()
    assert [c.name for c in cases] == ["adaptive_15000kg", "adaptive_1500kg", "adaptive_375kg"]
    assert all(c.controller.kind == "adaptive" and c.output.dir == "flexpin-out/payload-sweep" for c in cases)
    for c, m in zip(cases, (15000.0, 1500.0, 375.0)):
        p = c.payload.build()
        np.testing.assert_allclose(p.params, Payload.paper().scaled(m).params)
        np.testing.assert_allclose(p.com, [5.0, 0, 0])  # same shape, lighter


def test_file_overrides_only_what_it_names(tmp_path):
    f = tmp_path / "x.toml"
    f.write_text("t_final = 2.5\n[controller]\nkind = 'pd'\nmu = 0.5\n")
    s = load_scenario(f)
    assert s.name == "x" and s.t_final == 2.5
    assert s.controller == ControllerSpec("pd", 1.0, 0.5)
    assert s.payload == PayloadSpec() and s.trajectory == TrajectorySpec()


def test_payload_forms(tmp_path):
    scaled = scenario_from_dict({"payload": {"mass": 1500}}).payload.build()
    np.testing.assert_allclose(scaled.params, Payload.paper().scaled(1500).params)
    diag = scenario_from_dict({"payload": {"mass": 10, "first_moment": [1, 0, 0], "inertia": [1, 2, 2]}}).payload
    full = scenario_from_dict(
        {"payload": {"mass": 10, "first_moment": [1, 0, 0], "inertia": [[1, 0, 0], [0, 2, 0], [0, 0, 2]]}}
    ).payload
    assert diag == full
    assert full.build().mass == 10.0


def test_theta_final_broadcasts_and_lists(tmp_path):
    s1 = scenario_from_dict({"trajectory": {"theta_final": 0.3}})
    s2 = scenario_from_dict({"trajectory": {"theta_final": [0.3] * 6}})
    t1 = prepare(s1)[0].trajectory
    t2 = prepare(s2)[0].trajectory
    np.testing.assert_allclose(t1.theta_final, t2.theta_final)


def test_round_trip_through_dict():
    for s in (
        load_scenario("paper"),
        load_scenario("payload-sweep"),
        scenario_from_dict(
            {
                "controller": {"kind": "adaptive", "Gamma": [1.0] * 10, "Lambda": 2.0, "a_hat0": [1.0] * 10},
                "trajectory": {"kind": "waypoints", "waypoints": [[0.1] * 6, [0.2] * 6], "durations": [3, 4]},
                "robot": {"rigid": True},
            }
        ),
    ):
        back = scenario_from_dict(s.to_dict(), source=s.source)
        assert back == s


def test_dataclasses_are_frozen():
    s = Scenario()
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.t_final = 1.0  # type: ignore[misc]


def test_programmatic_construction_validates():
    with pytest.raises(InputError, match=r"controller.mu: must be in \[0, 1\)"):
        ControllerSpec(mu=1.0)
    with pytest.raises(InputError, match="payload.mass: must be > 0 kg"):
        PayloadSpec(mass=-1.0)
    with pytest.raises(InputError, match="controller.Gamma: only used by kind = 'adaptive'"):
        ControllerSpec(kind="pd", Gamma=(1.0,) * 10)


def test_urdf_robot_with_explicit_booms(tmp_path):
    beams = flexpin.srms_beams()
    lines = [f"[robot]\nurdf = '{SRMS_URDF.name}'\nee_frame = 'ee'\n"]
    for name, b in beams.items():
        lines.append(
            f"[robot.flexible.{name}]\n"
            + "".join(f"{k} = {getattr(b, k)!r}\n" for k in ("length", "rho_A", "EI_y", "EI_z", "EA", "rho_J", "GJ"))
        )
    f = tmp_path / "arm.toml"
    f.write_text("".join(lines).replace("True", "true"))
    (tmp_path / SRMS_URDF.name).write_bytes(SRMS_URDF.read_bytes())  # relative to the scenario file
    s = load_scenario(f)
    assert s.robot.preset is None and Path(s.robot.urdf) == tmp_path / SRMS_URDF.name
    arm = prepare(s)[0].arm
    ref = flexpin.srms(payload=Payload.paper())
    assert arm.nq == ref.nq == 18
    q = np.linspace(-0.01, 0.02, 18)
    np.testing.assert_allclose(arm.mass_matrix(q), ref.mass_matrix(q), rtol=1e-12, atol=1e-9)


def test_rigid_and_damped_overrides():
    arm = prepare(scenario_from_dict({"robot": {"rigid": True}}))[0].arm
    assert arm.nq == 6
    d = prepare(scenario_from_dict({"robot": {"flexible": {"link2": {"damping_ratio": 0.02}}}}))[0].arm
    assert dict(d.describe()["flexible"])["link2"]["damping_ratio"] == 0.02
    assert dict(d.describe()["flexible"])["link3"]["damping_ratio"] == 0.0


# ---------------------------------------------------------------------------- waypoints
def test_waypoints_rest_at_each_and_match_finite_differences():
    kin = flexpin.srms(flexible=False).rigid
    w = WaypointTrajectory(kin, [[0.2] * 6, [0.4, 0.1, 0.3, 0.2, 0.0, 0.4]], [5.0, 7.0])
    assert w.T == 12.0
    for t in (0.0, 5.0, 12.0, 20.0):
        np.testing.assert_allclose(w.joint(t)[1], 0.0, atol=1e-12)
    np.testing.assert_allclose(w.joint(5.0)[0], 0.2)
    np.testing.assert_allclose(w.joint(12.0)[0], [0.4, 0.1, 0.3, 0.2, 0.0, 0.4])
    h = 1e-5
    for t in (1.3, 6.1, 10.0):
        th_p, th_m = w.joint(t + h)[0], w.joint(t - h)[0]
        np.testing.assert_allclose(w.joint(t)[1], (th_p - th_m) / (2 * h), rtol=1e-6, atol=1e-9)
        d, dp, dm = w(t), w(t + h), w(t - h)
        np.testing.assert_allclose(d.rho_dot, (dp.rho - dm.rho) / (2 * h), rtol=1e-5, atol=1e-8)
        np.testing.assert_allclose(d.rho_ddot, (dp.rho_dot - dm.rho_dot) / (2 * h), rtol=1e-4, atol=1e-7)


def test_waypoint_single_segment_equals_the_cycloid():
    kin = flexpin.srms(flexible=False).rigid
    c = flexpin.CycloidalTrajectory.paper(kin)
    w = WaypointTrajectory(kin, [[0.4] * 6], [20.0])
    for t in (0.0, 3.3, 10.0, 19.9, 25.0):
        for a, b in zip(c.joint(t), w.joint(t)):
            np.testing.assert_allclose(a, b, atol=1e-15)


def test_paper_path_starts_at_rest_at_a_singularity_and_passes():
    """θ = 0 (arm straight) has rank-5 J_θ; the paper starts there at rest: allowed."""
    kin = flexpin.srms(flexible=False).rigid
    s = np.linalg.svd(kin.body_jacobian(np.zeros(6)), compute_uv=False)
    assert s[-1] / s[0] < 1e-12
    prepare(Scenario())  # no SingularityError


# ---------------------------------------------------------------------------- the run path
def test_run_calls_run_case_with_the_scenario(tmp_path, fake):
    s = scenario_from_dict(
        {
            "t_final": 2.0,
            "controller": {"kind": "adaptive", "Omega_c": 2.0, "a_hat0": list(range(10))},
            "integrator": {"rtol": 1e-5, "dt_out": 0.05},
            "name": "x",
        }
    )
    res = run(s, out=tmp_path)
    (kw,) = fake.calls
    assert kw["controller"] == "adaptive" and kw["t_final"] == 2.0 and kw["name"] == "x"
    assert kw["gains"] == {"Omega_c": 2.0, "mu": 0.99}
    np.testing.assert_array_equal(kw["a_hat0"], np.arange(10.0))
    assert (kw["rtol"], kw["dt_out"], kw["progress"]) == (1e-5, 0.05, False)
    assert kw["trajectory"].T == 20.0 and kw["arm"].payload is kw["payload"]
    assert res.meta["scenario"]["name"] == "x"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.npz", "x_errors.csv"]


def test_run_without_output_dir_saves_nothing(tmp_path, fake, monkeypatch):
    monkeypatch.chdir(tmp_path)
    res = run(scenario_from_dict({"t_final": 1.0}))
    assert res.ok and list(tmp_path.iterdir()) == []


def test_gain_overrides_become_matrices(fake, tmp_path):
    s = scenario_from_dict({"controller": {"Lambda": [1, 2, 3, 4, 5, 6], "K_d": [1.0] * 6, "Gamma": [2.0] * 10}})
    g = s.controller.gains()
    np.testing.assert_array_equal(g["Lambda"], np.diag([1.0, 2, 3, 4, 5, 6]))
    np.testing.assert_array_equal(g["K_d"], np.eye(6))
    np.testing.assert_array_equal(g["Gamma"], 2 * np.eye(10))
    assert scenario_from_dict({"controller": {"Lambda": 3}}).controller.gains()["Lambda"] == 3.0


def test_npz_only_output(tmp_path, fake):
    run(scenario_from_dict({"output": {"files": ["npz"]}, "name": "n"}), out=tmp_path)
    assert [p.name for p in tmp_path.iterdir()] == ["n.npz"]


def test_flags_and_file_build_the_same_scenario(tmp_path):
    ns = dict(controller="pd", payload_mass=1500.0, t_final=3.0, out=None)
    flags = scenario_from_args(argparse.Namespace(scenario=None, **ns))
    filed = scenario_from_args(argparse.Namespace(scenario="paper", **ns))
    assert _physics(flags) == _physics(filed)
    assert flags.name == "pd_1500kg"


def test_cli_run_prints_status_and_writes(tmp_path, capsys, fake):
    out = tmp_path / "o"
    assert main(["run", "paper", "--t-final", "1", "--out", str(out)]) == 0
    cap = capsys.readouterr()
    assert "running paper: srms (flexible link2+link3), payload 15000 kg" in cap.err
    assert "paper: ok, t = 1 s" in cap.out
    assert fake.calls[0]["progress"] is True  # --quiet not given
    r = load_result(out / "paper.npz")
    assert r.meta["scenario"]["t_final"] == 1.0


def test_cli_check_runs_nothing(tmp_path, capsys, fake):
    assert main(["check", "payload-sweep"]) == 0
    out = capsys.readouterr().out
    assert "ok (3 cases; nothing run)" in out and "adaptive_375kg" in out
    assert not fake.calls


def test_view_plays_each_result(tmp_path, capsys, fake, monkeypatch):
    viz = pytest.importorskip("flexpin.viz")
    played = []

    class Live:
        url = "http://127.0.0.1:7000/static/"
        server = None

        def close(self):
            played.append("closed")

    def play(result, arm=None, port=None, **kw):
        played.append((result.meta["name"], arm.nq, port))
        return Live()

    monkeypatch.setattr(viz, "play", play)
    code = main(
        ["run", "--controller", "pd", "--t-final", "1", "--out", str(tmp_path), "--quiet", "--view", "--hold", "0"]
    )
    assert code == 0, capsys.readouterr().err
    assert played == [("pd_15000kg", 18, None), "closed"]
    assert "view pd_15000kg: open http://127.0.0.1:7000/static/" in capsys.readouterr().out


# ---------------------------------------------------------------------------- results
def test_result_save_to_a_folder(tmp_path):
    arm = flexpin.srms(flexible=False)
    r = fakes.fake_result(arm, 0.3, name="case7")
    p = r.save(tmp_path)
    assert p == tmp_path / "case7.npz"
    assert load_result(p).t[-1] == pytest.approx(0.3)
    assert r.save(tmp_path / "explicit.npz") == tmp_path / "explicit.npz"
    assert sorted(x.name for x in tmp_path.iterdir()) == ["case7.npz", "explicit.npz"]


def test_mass_override_scales_a_full_base_payload():
    base = {
        "payload": {"mass": 100.0, "first_moment": [200.0, 0, 0], "inertia": [10.0, 500.0, 500.0]},
        "cases": [{"name": "half", "payload": {"mass": 50.0}}],
    }
    (c,) = scenario_from_dict(base).expand()
    p = c.payload.build()
    assert p.mass == 50.0
    np.testing.assert_allclose(p.first_moment, [100.0, 0, 0])
    np.testing.assert_allclose(np.diag(p.inertia), [5.0, 250.0, 250.0])


def test_flags_over_a_file_rename_the_result():
    ns = dict(controller="pd", payload_mass=None, t_final=None, out=None)
    s = scenario_from_args(argparse.Namespace(scenario="paper", **ns))
    assert s.name == "paper_pd_15000kg" and s.controller.kind == "pd"
    ns["controller"] = None
    assert scenario_from_args(argparse.Namespace(scenario="paper", **ns)).name == "paper"


def test_flags_that_change_a_sweep_are_refused():
    ns = dict(controller="pd", payload_mass=None, t_final=None, out=None)
    with pytest.raises(InputError, match="--controller: not allowed with a sweep scenario"):
        scenario_from_args(argparse.Namespace(scenario="payload-sweep", **ns))
    ns.update(controller=None, t_final=2.0)
    assert all(
        c.t_final == 2.0 for c in scenario_from_args(argparse.Namespace(scenario="payload-sweep", **ns)).expand()
    )


def test_result_files_get_ordinary_permissions(tmp_path):
    import os
    import stat

    arm = flexpin.srms(flexible=False)
    p = fakes.fake_result(arm, 0.1, name="perm").save(tmp_path)
    um = os.umask(0o022)
    os.umask(um)
    assert stat.S_IMODE(p.stat().st_mode) == 0o666 & ~um


def test_arm_starts_on_the_path(tmp_path, fake):
    """θ(0) ≠ 0: run_case gets q0 = col{θ(0), 0} so the arm starts at rest on the path."""
    s = scenario_from_dict({"t_final": 1.0, "trajectory": {"theta_start": [0.1] * 6, "theta_final": 0.3}})
    run(s)
    q0 = fake.calls[0]["q0"]
    np.testing.assert_array_equal(q0[:6], 0.1)
    np.testing.assert_array_equal(q0[6:], 0.0)
    assert q0.size == 18
    run(Scenario(t_final=1.0))
    assert "q0" not in fake.calls[1]  # the paper's start: the contract's call, unchanged


@pytest.mark.skipif(not fakes.has_experiment(), reason="flexpin.experiment not written yet")
def test_real_waypoint_run(tmp_path, capsys):
    f = tmp_path / "wp.toml"
    f.write_text(
        "t_final = 0.3\n[trajectory]\nkind = 'waypoints'\n"
        "waypoints = [[0.3, 0.2, 0.5, 0.2, 0.1, 0.3], [0.2, 0.4, 0.6, 0.1, 0.2, 0.2]]\n"
        "durations = [8.0, 6.0]\n[controller]\nkind = 'fixed'\n"
    )
    assert main(["run", str(f), "--out", str(tmp_path / "o"), "--quiet"]) == 0, capsys.readouterr().err
    r = load_result(tmp_path / "o" / "wp.npz")
    assert r.ok and r.meta["scenario"]["trajectory"]["durations"] == [8.0, 6.0]
    assert np.abs(r.extra["tip_error"][:, :3]).max() < 0.05


def test_mu_zero_is_allowed(monkeypatch):
    """μ ∈ [0, 1): μ = 0 (the rigid, joint-based tip estimate) passes every check, gains included."""
    fakes.install(monkeypatch, gains_check=True)
    prepare(scenario_from_dict({"controller": {"mu": 0.0}}))
