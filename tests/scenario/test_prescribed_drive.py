"""Scenario files with ``[trajectory] drive = "prescribed"``: loading, checks, runs and files."""

from __future__ import annotations

import numpy as np
import pytest

import flexpin
from flexpin.cli import main
from flexpin.errors import InputError
from flexpin.scenario import (
    ControllerSpec,
    Scenario,
    TrajectorySpec,
    check_scenario,
    load_scenario,
    packaged_scenarios,
    run,
    scenario_from_dict,
)

PRESCRIBED = {"t_final": 0.3, "trajectory": {"drive": "prescribed", "T": 5.0}}


def test_drive_defaults_to_the_controller_and_round_trips():
    s = scenario_from_dict({})
    assert s.trajectory.drive == "controller" and "drive" not in s.to_dict()["trajectory"]
    p = scenario_from_dict(PRESCRIBED)
    assert p.trajectory.drive == "prescribed"
    d = p.to_dict()
    assert d["trajectory"]["drive"] == "prescribed" and "controller" not in d
    assert scenario_from_dict(d) == p
    assert "prescribed joint motion (no controller)" in p.summary()


def test_bad_drive_and_a_controller_beside_a_prescribed_path_are_refused(tmp_path):
    with pytest.raises(InputError, match=r"^trajectory\.drive: .*'prescribed'"):
        scenario_from_dict({"trajectory": {"drive": "torque"}})
    with pytest.raises(InputError, match=r"^controller: not used with trajectory\.drive = 'prescribed'"):
        scenario_from_dict({**PRESCRIBED, "controller": {"kind": "pd"}})
    # the Python API: a controller that would be ignored is named by the checks
    sc = Scenario(trajectory=TrajectorySpec(drive="prescribed"), controller=ControllerSpec(kind="pd"))
    with pytest.raises(InputError, match=r"^controller: not used with trajectory\.drive = 'prescribed'"):
        check_scenario(sc)
    f = tmp_path / "bad.toml"
    f.write_text('[trajectory]\ndrive = "prescribed"\n[controller]\nkind = "fixed"\n')
    assert main(["check", str(f)]) == 2


def test_a_sweep_may_mix_controlled_and_prescribed_cases():
    d = {
        "controller": {"kind": "pd"},
        "cases": [
            {"name": "pd"},
            {"name": "prescribed", "trajectory": {"drive": "prescribed"}},
        ],
    }
    pd, pres = scenario_from_dict(d).cases
    assert pd.controller.kind == "pd" and pd.trajectory.drive == "controller"
    assert pres.trajectory.drive == "prescribed" and pres.controller == ControllerSpec()
    bad = {"cases": [{"name": "p", "trajectory": {"drive": "prescribed"}, "controller": {"kind": "pd"}}]}
    with pytest.raises(InputError, match=r"^cases\[0\]\.controller: not used"):
        scenario_from_dict(bad)


def test_packaged_prescribed_scenario_checks(capsys):
    assert "paper-prescribed" in packaged_scenarios()
    s = load_scenario("paper-prescribed")
    assert s.trajectory.drive == "prescribed" and s.t_final == 30.0
    assert main(["check", "paper-prescribed"]) == 0
    assert "prescribed joint motion" in capsys.readouterr().out


def test_prescribed_run_writes_the_files_of_a_run(tmp_path):
    """A real (short) run: the joints on the path, the torques recorded, npz + csv written, the
    tip error of the csv the booms' elastic tip deflection ρ − F(θ)."""
    sc = scenario_from_dict({**PRESCRIBED, "name": "pres", "output": {"dir": str(tmp_path)}})
    res = run(sc)
    assert res.ok and res.meta["drive"] == "prescribed" and res.meta["scenario"]["trajectory"]["drive"] == "prescribed"
    assert {p.name for p in tmp_path.iterdir()} == {"pres.npz", "pres_errors.csv"}
    back = flexpin.load_result(tmp_path / "pres.npz")
    traj = flexpin.CycloidalTrajectory(flexpin.srms(flexible=False).rigid, np.full(6, 0.4), 5.0)
    th = np.array([traj.joint(t)[0] for t in back.t])
    np.testing.assert_allclose(back.q[:, :6], th, rtol=0, atol=1e-15)
    assert np.abs(back.tau).max() > 100.0  # (θ̈ ramps up from 0: 0.3 s into a 5 s cycloid)
    rho_rigid = np.array([traj(t).rho for t in back.t])
    np.testing.assert_allclose(back.extra["tip_error"], back.tip_pose - rho_rigid, rtol=0, atol=1e-12)
    assert np.abs(back.extra["tip_error"]).max() > 1e-6  # the booms do deflect


TWO_LINK = """<?xml version="1.0"?>
<robot name="two_link" xmlns:flexpin="https://flexpin.dev/urdf">
  <link name="base"/>
  <link name="l1"><inertial><origin xyz="0.5 0 0"/><mass value="10"/>
    <inertia ixx="0.05" ixy="0" ixz="0" iyy="0.9" iyz="0" izz="0.9"/></inertial></link>
  <link name="l2"><inertial><origin xyz="0.75 0 0"/><mass value="6"/>
    <inertia ixx="0.02" ixy="0" ixz="0" iyy="1.2" iyz="0" izz="1.2"/></inertial>
    <flexpin:beam rho_A="3.0" EI_y="2e3" EI_z="3e3" EA="1e7" rho_J="0.01" GJ="1e3" n_bending="2"/></link>
  <link name="ee"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>
    <origin xyz="1 0 0"/><axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="ee_fixed" type="fixed"><parent link="l2"/><child link="ee"/><origin xyz="1.5 0 0"/></joint>
</robot>
"""


def test_prescribed_drive_needs_no_six_joints_and_may_cross_a_kinematic_singularity(tmp_path):
    """A two-joint URDF arm (the μ-tip laws need six) runs prescribed; the SRMS path through the
    stretched pose θ = 0 in motion (J_θ of rank 5 there) is refused for a controller and fine
    when the joints are prescribed (no law inverts J_θ)."""
    (tmp_path / "arm.urdf").write_text(TWO_LINK)
    d = {
        "t_final": 0.2,
        "robot": {"urdf": "arm.urdf"},
        "payload": {"mass": 2.0},
        "trajectory": {"theta_start": [0.0, -0.3], "theta_final": [0.5, 0.3], "T": 1.0, "drive": "prescribed"},
        "output": {"dir": str(tmp_path / "out")},
    }
    res = run(scenario_from_dict(d, base_dir=tmp_path))
    assert res.ok and res.q.shape[1] == 2 + 6 and np.abs(res.tau).max() > 0.1
    np.testing.assert_allclose(res.q[0, :2], [0.0, -0.3], rtol=0, atol=1e-15)
    d["trajectory"]["drive"] = "controller"
    with pytest.raises(InputError, match=r"needs at least 6 actuated joints"):
        check_scenario(scenario_from_dict(d, base_dir=tmp_path))
    through = {"trajectory": {"theta_start": -0.1, "theta_final": 0.1, "T": 2.0}}
    with pytest.raises(flexpin.SingularityError, match=r"kinematic singularity"):
        check_scenario(scenario_from_dict(through))
    through["trajectory"]["drive"] = "prescribed"
    check_scenario(scenario_from_dict(through))
