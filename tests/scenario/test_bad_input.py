"""Every bad input of issue 6: a one-line error naming the field, exit code 2, nothing run, nothing
written.  All of these fail in validation, so none simulates anything."""

from __future__ import annotations

import re
import socket
from pathlib import Path

import pytest

from flexpin.cli import main

import _scenario_fakes as fakes

SRMS_URDF = Path(__file__).resolve().parents[2] / "urdf" / "srms.urdf"
#: the SRMS booms in full, for URDF-based scenarios (no preset defaults there)
BOOMS = """
[robot.flexible.link2]
length = 6.37
rho_A = 25.0782
EI_y = 4.61712e6
EI_z = 4.61712e6
EA = 3.21259e9
rho_J = 7.20845e-2
GJ = 2.32679e6
"""


@pytest.fixture
def fake(monkeypatch):
    """A run_case that must never be reached by a bad input."""
    f = fakes.install(monkeypatch)

    def boom(kw):
        raise AssertionError("bad input reached run_case")

    f.behaviour = boom
    return f


def _run(tmp_path, capsys, text=None, extra=(), command="run"):
    out = tmp_path / "out"
    argv = [command]
    if text is not None:
        f = tmp_path / "s.toml"
        f.write_text(text)
        argv.append(str(f))
    argv += list(extra)
    if command == "run":
        argv += ["--out", str(out), "--quiet"]
    code = main(argv)
    cap = capsys.readouterr()
    return code, cap.err, out


def _assert_bad(code, err, out, *fragments):
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, f"expected one line, got: {err!r}"
    assert lines[0].startswith("flexpin: error: "), lines[0]
    for frag in fragments:
        assert frag in lines[0], (frag, lines[0])
    assert not out.exists() or not any(out.iterdir()), f"files written: {list(out.iterdir())}"


def test_malformed_toml(tmp_path, capsys, fake):
    code, err, out = _run(tmp_path, capsys, "[controller\nkind = 'pd'\n")
    _assert_bad(code, err, out, "scenario:", "not valid TOML", "line 1")
    assert not fake.calls


def test_unknown_key_top_level_suggests(tmp_path, capsys, fake):
    code, err, out = _run(tmp_path, capsys, "[controler]\nkind = 'pd'\n")
    _assert_bad(code, err, out, "controler: unknown key", "did you mean 'controller'?")


def test_unknown_key_nested_suggests(tmp_path, capsys, fake):
    code, err, out = _run(tmp_path, capsys, "[controller]\nomega_c = 2.0\n")
    _assert_bad(code, err, out, "controller.omega_c: unknown key", "did you mean 'Omega_c'?")


def test_unknown_key_in_beam(tmp_path, capsys, fake):
    code, err, out = _run(tmp_path, capsys, "[robot.flexible.link2]\nEIy = 1.0\n")
    _assert_bad(code, err, out, "robot.flexible.link2.EIy: unknown key", "did you mean 'EI_y'?")


def test_missing_scenario_file(tmp_path, capsys, fake):
    code, err, out = _run(tmp_path, capsys, None, [str(tmp_path / "nope.toml")])
    _assert_bad(code, err, out, "scenario: file not found", "nope.toml")


def test_no_scenario_and_no_controller(tmp_path, capsys, fake):
    code, err, out = _run(tmp_path, capsys, None)
    _assert_bad(code, err, out, "give a SCENARIO.toml or --controller")


def test_missing_urdf(tmp_path, capsys, fake):
    code, err, out = _run(tmp_path, capsys, "[robot]\nurdf = 'missing.urdf'\n")
    _assert_bad(code, err, out, "robot.urdf: file not found", "missing.urdf")


def test_malformed_urdf_not_xml(tmp_path, capsys, fake):
    (tmp_path / "bad.urdf").write_text("<robot name='x'><link name='a'></robot")
    code, err, out = _run(tmp_path, capsys, "[robot]\nurdf = 'bad.urdf'\n")
    _assert_bad(code, err, out, "robot.urdf: bad.urdf is not well-formed XML", "line 1")


def test_malformed_urdf_invalid_robot(tmp_path, capfd, fake):
    (tmp_path / "bad.urdf").write_text(
        "<?xml version='1.0'?><robot name='x'><link name='a'/><link name='b'/>"
        "<joint name='j' type='revolute'><parent link='a'/><child link='b'/></joint></robot>"
    )
    # capfd sees the C-level stderr too: urdfdom's own chatter must be swallowed
    code, err, out = _run(tmp_path, capfd, "[robot]\nurdf = 'bad.urdf'\n")
    _assert_bad(code, err, out, "robot.urdf: bad.urdf is not a valid URDF", "does not specify limits")
    assert "urdf_parser" not in err


def test_urdf_not_a_robot(tmp_path, capsys, fake):
    (tmp_path / "x.urdf").write_text("<?xml version='1.0'?><sdf/>")
    code, err, out = _run(tmp_path, capsys, "[robot]\nurdf = 'x.urdf'\n")
    _assert_bad(code, err, out, "robot.urdf:", "not a URDF", "<sdf>")


def test_unknown_flexible_link(tmp_path, capsys, fake):
    text = f"[robot]\nurdf = '{SRMS_URDF}'\n" + BOOMS.replace("link2]", "link22]")
    code, err, out = _run(tmp_path, capsys, text)
    _assert_bad(code, err, out, "robot.flexible.link22: no link named 'link22'", "did you mean")


def test_unknown_ee_frame(tmp_path, capsys, fake):
    code, err, out = _run(tmp_path, capsys, "[robot]\nee_frame = 'tool0'\n")
    _assert_bad(code, err, out, "robot.ee_frame: no frame named 'tool0'", "frames:")


def test_beam_length_disagrees_with_urdf(tmp_path, capsys, fake):
    code, err, out = _run(tmp_path, capsys, "[robot.flexible.link2]\nlength = 6.0\n")
    _assert_bad(code, err, out, "robot.flexible['link2'].length", "disagrees", "6.37")


@pytest.mark.parametrize("prop", ["length", "rho_A", "EI_y", "EI_z", "EA", "rho_J", "GJ"])
def test_non_positive_beam_property(tmp_path, capsys, fake, prop):
    code, err, out = _run(tmp_path, capsys, f"[robot.flexible.link3]\n{prop} = -1.0\n")
    _assert_bad(code, err, out, f"robot.flexible.link3.{prop}: must be > 0", "-1.0")


def test_zero_beam_property(tmp_path, capsys, fake):
    code, err, out = _run(tmp_path, capsys, "[robot.flexible.link3]\nEI_z = 0\n")
    _assert_bad(code, err, out, "robot.flexible.link3.EI_z: must be > 0")


def test_urdf_beam_missing_property(tmp_path, capsys, fake):
    # on a link with no <flexpin:beam> element the table is the whole beam
    untagged = re.sub(r"\s*<flexpin:beam\b[^>]*/>", "", SRMS_URDF.read_text(), flags=re.S)
    (tmp_path / "untagged.urdf").write_text(untagged)
    text = "[robot]\nurdf = 'untagged.urdf'\n" + BOOMS.replace("GJ = 2.32679e6\n", "")
    code, err, out = _run(tmp_path, capsys, text)
    _assert_bad(code, err, out, "robot.flexible.link2.GJ: missing")


def test_negative_mass(tmp_path, capsys, fake):
    code, err, out = _run(tmp_path, capsys, "[payload]\nmass = -5.0\n")
    _assert_bad(code, err, out, "payload.mass: must be > 0 kg", "-5.0")


def test_negative_mass_flag(tmp_path, capsys, fake):
    code, err, out = _run(tmp_path, capsys, None, ["--controller", "adaptive", "--payload-mass", "-5"])
    _assert_bad(code, err, out, "payload.mass: must be > 0 kg")


def test_inertia_not_positive_definite(tmp_path, capsys, fake):
    # about the end-effector origin; with c_t = 0 this is the inertia about the COM
    text = "[payload]\nmass = 100.0\nfirst_moment = [0, 0, 0]\ninertia = [10.0, -1.0, 10.0]\n"
    code, err, out = _run(tmp_path, capsys, text)
    _assert_bad(code, err, out, "payload.inertia:", "positive definite")


def test_inertia_not_positive_definite_about_com(tmp_path, capsys, fake):
    # J_t positive definite about the end-effector origin, but not about the COM 5 m away
    text = "[payload]\nmass = 100.0\nfirst_moment = [500.0, 0, 0]\ninertia = [10.0, 2000.0, 2000.0]\n"
    code, err, out = _run(tmp_path, capsys, text)
    _assert_bad(code, err, out, "payload.inertia:", "centre of mass must be positive definite")


def test_inertia_triangle_inequality(tmp_path, capsys, fake):
    text = "[payload]\nmass = 100.0\nfirst_moment = [0, 0, 0]\ninertia = [[1, 0, 0], [0, 1, 0], [0, 0, 3]]\n"
    code, err, out = _run(tmp_path, capsys, text)
    _assert_bad(code, err, out, "payload.inertia:", "triangle inequality")


def test_inertia_not_symmetric(tmp_path, capsys, fake):
    text = "[payload]\nmass = 100.0\nfirst_moment = [0, 0, 0]\ninertia = [[2, 1, 0], [0, 2, 0], [0, 0, 3]]\n"
    code, err, out = _run(tmp_path, capsys, text)
    _assert_bad(code, err, out, "payload.inertia:", "symmetric")


def test_payload_incomplete(tmp_path, capsys, fake):
    code, err, out = _run(tmp_path, capsys, "[payload]\nmass = 100.0\nfirst_moment = [0, 0, 0]\n")
    _assert_bad(code, err, out, "payload.inertia: missing")


@pytest.mark.parametrize("mu", ["1.0", "-0.1", "1.5"])
def test_mu_outside_unit_interval(tmp_path, capsys, fake, mu):
    code, err, out = _run(tmp_path, capsys, f"[controller]\nmu = {mu}\n")
    _assert_bad(code, err, out, "controller.mu: must be in [0, 1)", mu)


@pytest.mark.parametrize("w", ["0.0", "-1.0"])
def test_omega_c_not_positive(tmp_path, capsys, fake, w):
    code, err, out = _run(tmp_path, capsys, f"[controller]\nOmega_c = {w}\n")
    _assert_bad(code, err, out, "controller.Omega_c: must be > 0 rad/s")


def test_unknown_controller(tmp_path, capsys, fake):
    code, err, out = _run(tmp_path, capsys, "[controller]\nkind = 'adaptve'\n")
    _assert_bad(code, err, out, "controller.kind: 'adaptve' is not allowed", "did you mean 'adaptive'?")


def test_gain_not_positive_definite(tmp_path, capsys, fake):
    code, err, out = _run(tmp_path, capsys, "[controller]\nLambda = [1, 1, 1, 1, 1, -1]\n")
    _assert_bad(code, err, out, "controller.Lambda[5]: must be > 0")


@pytest.mark.parametrize("T", ["0.0", "-20.0"])
def test_trajectory_duration_not_positive(tmp_path, capsys, fake, T):
    code, err, out = _run(tmp_path, capsys, f"[trajectory]\nT = {T}\n")
    _assert_bad(code, err, out, "trajectory.T: must be > 0 s")


def test_waypoint_duration_not_positive(tmp_path, capsys, fake):
    text = "[trajectory]\nkind = 'waypoints'\nwaypoints = [[0.2, 0.2, 0.2, 0.2, 0.2, 0.2]]\ndurations = [0]\n"
    code, err, out = _run(tmp_path, capsys, text)
    _assert_bad(code, err, out, "trajectory.durations[0]: must be > 0 s")


def test_waypoint_wrong_length(tmp_path, capsys, fake):
    text = "[trajectory]\nkind = 'waypoints'\nwaypoints = [[0.2, 0.2, 0.2]]\ndurations = [5]\n"
    code, err, out = _run(tmp_path, capsys, text)
    _assert_bad(code, err, out, "trajectory.waypoints[0]: expected 6 numbers")


@pytest.mark.parametrize("t", ["0", "-1.0"])
def test_t_final_not_positive(tmp_path, capsys, fake, t):
    code, err, out = _run(tmp_path, capsys, f"t_final = {t}\n")
    _assert_bad(code, err, out, "t_final: must be > 0 s")


def test_t_final_not_positive_flag(tmp_path, capsys, fake):
    code, err, out = _run(tmp_path, capsys, None, ["--controller", "pd", "--t-final", "0"])
    _assert_bad(code, err, out, "t_final: must be > 0 s")


@pytest.mark.parametrize(
    "text, field",
    [
        ("[controller]\nmu = nan\n", "controller.mu"),
        ("t_final = inf\n", "t_final"),
        ("[payload]\nmass = 1.0\nfirst_moment = [0, 0, 0]\ninertia = [1.0, -inf, 1.0]\n", "payload.inertia[1]"),
        ("[trajectory]\ntheta_final = [0.4, 0.4, nan, 0.4, 0.4, 0.4]\n", "trajectory.theta_final[2]"),
        ("[robot.flexible.link2]\nEI_y = -nan\n", "robot.flexible.link2.EI_y"),
        ("[[cases]]\nname = 'a'\npayload.mass = inf\n", "cases[0].payload.mass"),
    ],
)
def test_nan_inf_anywhere(tmp_path, capsys, fake, text, field):
    code, err, out = _run(tmp_path, capsys, text)
    _assert_bad(code, err, out, f"{field}: ", "is not allowed: every number must be finite")


def test_nan_flag(tmp_path, capsys, fake):
    code, err, out = _run(tmp_path, capsys, None, ["--controller", "pd", "--payload-mass", "nan"])
    _assert_bad(code, err, out, "payload.mass", "finite")


def test_kinematic_singularity(tmp_path, capsys, fake):
    # the elbow swings through 0: the booms line up (rank 5) while the arm is moving
    text = "[trajectory]\ntheta_start = [0, 0, -0.4, 0, 0, 0]\ntheta_final = [0, 0, 0.4, 0, 0, 0]\n"
    code, err, out = _run(tmp_path, capsys, text)
    _assert_bad(code, err, out, "trajectory: the path passes through a kinematic singularity", "t = 10 s")


def test_kinematic_singularity_between_samples(tmp_path, capsys, fake):
    # the crossing falls between the path samples; the refinement still finds it
    text = (
        "[trajectory]\nkind = 'waypoints'\ntheta_start = [0.1, 0.1, -0.3, 0.1, 0.1, 0.1]\n"
        "waypoints = [[0.1, 0.1, 0.47, 0.1, 0.1, 0.1]]\ndurations = [7.3]\n"
    )
    code, err, out = _run(tmp_path, capsys, text)
    _assert_bad(code, err, out, "kinematic singularity")


def test_euler_singularity(tmp_path, capsys, fake):
    # shoulder yaw through pi/2 with the elbow and wrist bends cancelling: the tip x axis
    # points along -z at theta1 = pi/2, i.e. psi2 = pi/2
    text = "[trajectory]\ntheta_start = [0, 0, 0.5, -0.5, 0, 0]\ntheta_final = [2.0, 0, 0.5, -0.5, 0, 0]\n"
    code, err, out = _run(tmp_path, capsys, text)
    _assert_bad(code, err, out, "trajectory: the tip reaches the 3-2-1 Euler singularity |psi2| = pi/2")


def test_unwritable_output_dir(tmp_path, capsys, fake):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    out = blocker / "results"
    code = main(["run", "--controller", "pd", "--t-final", "1", "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2
    assert err.strip().count("\n") == 0
    assert "--out: cannot write to" in err and "is not a folder" in err
    assert blocker.read_text() == "not a folder"
    assert not fake.calls


def test_unwritable_output_dir_in_file(tmp_path, capsys, fake):
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    f = tmp_path / "s.toml"
    f.write_text(f"[output]\ndir = '{blocker / 'sub'}'\n")
    code = main(["run", str(f), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and "output.dir: cannot write to" in err and err.count("\n") == 1


def test_output_dir_missing(tmp_path, capsys, fake, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "s.toml").write_text("t_final = 1.0\n")
    code = main(["run", "s.toml", "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and "output.dir: not set" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.toml"]


def test_meshcat_port_in_use(tmp_path, capsys, fake, monkeypatch):
    pytest.importorskip("flexpin.viz")
    vm = pytest.importorskip("flexpin.viz.meshcat_server")
    # hold two consecutive listening ports and let the viewer try only those two
    socks, base = [], None
    for start in range(20000, 40000, 7):
        try:
            ss = []
            for p in (start, start + 1):
                s = socket.socket()
                s.bind(("127.0.0.1", p))
                s.listen()
                ss.append(s)
            socks, base = ss, start
            break
        except OSError:
            for s in ss:
                s.close()
    assert base is not None
    monkeypatch.setattr(vm, "PORT_TRIES", 2, raising=False)
    try:
        code, err, out = _run(tmp_path, capsys, None, ["--controller", "pd", "--view", "--port", str(base)])
    finally:
        for s in socks:
            s.close()
    _assert_bad(code, err, out, "--port:", f"ports {base}..{base + 1} are all in use")


def test_check_reports_the_same_errors(tmp_path, capsys, fake):
    code, err, out = _run(tmp_path, capsys, "[controller]\nmu = 1.0\n", command="check")
    _assert_bad(code, err, out, "controller.mu: must be in [0, 1)")


def test_sweep_case_errors_name_the_case(tmp_path, capsys, fake):
    text = "[[cases]]\nname = 'ok'\n[[cases]]\nname = 'bad'\npayload.mass = 0\n"
    code, err, out = _run(tmp_path, capsys, text)
    _assert_bad(code, err, out, "cases[1].payload.mass: must be > 0 kg")


def test_sweep_duplicate_names(tmp_path, capsys, fake):
    text = "[[cases]]\nname = 'a'\n[[cases]]\nname = 'a'\n"
    code, err, out = _run(tmp_path, capsys, text)
    _assert_bad(code, err, out, "cases: two cases write the same file name 'a'")


def test_path_that_does_not_excite_the_adaptation(tmp_path, capsys, monkeypatch):
    pytest.importorskip("flexpin.control")
    fakes.install(monkeypatch, gains_check=True)
    # only the wrist roll moves: the tip does not translate, so Gamma's integral has zero
    # diagonal entries and the paper's formula is undefined
    text = "[trajectory]\ntheta_start = [0, 0, 0.5, 0, 0, 0]\ntheta_final = [0, 0, 0.5, 0, 0, 0.4]\n"
    code, err, out = _run(tmp_path, capsys, text)
    _assert_bad(code, err, out, "controller.Gamma:", "does not excite")
