"""Scenario files on a URDF with ``<flexpin:beam>`` elements (issue 20, item 3): no
``[robot.flexible]`` table needed; a table overrides a tagged link's properties; a malformed
element is a one-line ``flexpin check`` error with exit code 2."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

import flexpin
from flexpin.cli import main
from flexpin.scenario import load_scenario, prepare

SRMS_URDF = Path(__file__).resolve().parents[2] / "urdf" / "srms.urdf"


def _scenario(tmp_path: Path, robot_extra: str = "", urdf_text: str | None = None) -> Path:
    (tmp_path / "arm.urdf").write_text(SRMS_URDF.read_text() if urdf_text is None else urdf_text)
    f = tmp_path / "s.toml"
    f.write_text("[robot]\nurdf = 'arm.urdf'\n" + robot_extra)
    return f


def test_tagged_urdf_needs_no_flexible_table(tmp_path):
    s = load_scenario(_scenario(tmp_path))
    assert s.robot.flexible == ()
    assert "flexible link2+link3" in s.summary()
    arm = prepare(s)[0].arm
    ref = flexpin.srms(payload=flexpin.Payload.paper())
    assert [lk.name for lk in arm.links] == ["link2", "link3"] and arm.nq == ref.nq == 18
    q = np.linspace(-0.3, 0.2, 18)
    np.testing.assert_allclose(
        arm.mass_matrix(q), ref.mass_matrix(q), rtol=0, atol=1e-12 * np.abs(ref.mass_matrix(q)).max()
    )
    assert prepare(load_scenario(_scenario(tmp_path, "rigid = true\n")))[0].arm.nq == 6


def test_flexible_table_overrides_a_tagged_link(tmp_path):
    s = load_scenario(_scenario(tmp_path, "[robot.flexible.link2]\ndamping_ratio = 0.02\n"))
    beams = {lk.name: lk.beam for lk in prepare(s)[0].arm.links}
    ref = flexpin.srms_beams()
    assert beams == {"link2": dataclasses.replace(ref["link2"], damping_ratio=0.02), "link3": ref["link3"]}


def test_check_reports_a_malformed_tag_in_one_line(tmp_path, capsys):
    bad = SRMS_URDF.read_text().replace('EI_y="4617120.0" ', "", 1)
    code = main(["check", str(_scenario(tmp_path, urdf_text=bad))])
    err = capsys.readouterr().err
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("flexpin: error: robot.urdf: arm.urdf, link 'link2', <flexpin:beam> EI_y: missing"), (
        lines[0]
    )


def test_check_reports_an_unknown_attribute(tmp_path, capsys):
    bad = SRMS_URDF.read_text().replace('GJ="2326790.0"', 'GJJ="2326790.0"', 1)
    code = main(["check", str(_scenario(tmp_path, urdf_text=bad))])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert "link 'link2', <flexpin:beam>: unknown attribute 'GJJ'; did you mean 'GJ'?" in err


def test_malformed_tag_under_a_flexible_table_is_the_tag_error(tmp_path, capsys):
    bad = SRMS_URDF.read_text().replace('rho_A="25.0782"', 'rho_A="-1"', 1)
    code = main(["check", str(_scenario(tmp_path, "[robot.flexible.link2]\ndamping_ratio = 0.02\n", bad))])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert "robot.urdf: arm.urdf, link 'link2', <flexpin:beam> rho_A: must be a finite number > 0, got '-1'" in err
