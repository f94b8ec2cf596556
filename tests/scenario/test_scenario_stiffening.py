"""Scenario files and URDF tags with geometric stiffening and gravity (issue 20, items 1 and 4):
``[robot] gravity``, ``[robot.flexible.<link>] geometric_stiffening / n_stretch``, the
``<flexpin:beam geometric_stiffening="true"/>`` attribute, and their one-line errors in ``flexpin check``."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import flexpin
from flexpin.cli import main
from flexpin.errors import InputError
from flexpin.model.urdf_tags import read_beam_tags
from flexpin.scenario import load_scenario, prepare

ROOT = Path(__file__).resolve().parents[2]
SRMS_URDF = ROOT / "urdf" / "srms.urdf"
SPIN_URDF = ROOT / "urdf" / "spin_beam.urdf"


def _file(tmp_path: Path, text: str) -> Path:
    f = tmp_path / "s.toml"
    f.write_text(text)
    return f


def test_scenario_gravity_and_stiffening(tmp_path):
    f = _file(
        tmp_path,
        "[robot]\ngravity = [0, 0, -9.81]\n[robot.flexible.link2]\ngeometric_stiffening = true\nn_stretch = 2\n",
    )
    s = load_scenario(f)
    assert s.robot.gravity == (0.0, 0.0, -9.81)
    assert "geometric stiffening on link2" in s.summary() and "gravity [0, 0, -9.81]" in s.summary()
    arm = prepare(s)[0].arm
    b2, b3 = (lk.beam for lk in arm.links)
    assert b2.geometric_stiffening and b2.n_stretch == 2 and not b3.geometric_stiffening
    np.testing.assert_array_equal(arm.gravity, [0, 0, -9.81])
    assert arm.nq == 19  # link2 has a second stretch mode
    # the round trip through to_dict, and the default (zero) gravity stays out of it
    assert "gravity" in s.to_dict()["robot"]
    assert "gravity" not in load_scenario(_file(tmp_path, "")).to_dict()["robot"]
    assert main(["check", str(f)]) == 0


@pytest.mark.parametrize(
    "text, msg",
    [
        ("[robot]\ngravity = [0, -9.81]\n", "robot.gravity: expected 3 numbers"),
        ("[robot]\ngravity = 'down'\n", "robot.gravity: expected a list of 3 numbers"),
        ("[robot.flexible.link2]\ngeometric_stiffening = 'yes'\n", "robot.flexible.link2.geometric_stiffening"),
        (
            "[robot.flexible.link2]\ngeometric_stiffening = true\nstretch = false\n",
            "robot.flexible.link2.geometric_stiffening: needs the stretch mode",
        ),
        ("[robot.flexible.link3]\nn_stretch = 0\n", "robot.flexible.link3.n_stretch"),
    ],
)
def test_bad_fields_are_one_line_errors(tmp_path, capsys, text, msg):
    f = _file(tmp_path, text)
    assert main(["check", str(f)]) == 2
    err = capsys.readouterr().err
    assert msg in err and len(err.strip().splitlines()) == 1


def test_urdf_tag_attributes(tmp_path):
    """The packaged spin-up beam declares geometric_stiffening="true"; Pinocchio and yourdfpy load
    the file as a plain URDF; bad values are one-line errors naming the link and attribute."""
    beam = read_beam_tags(SPIN_URDF)["beam"]
    assert beam.geometric_stiffening and beam.n_stretch == 1 and not beam.torsion
    assert pin.buildModelFromUrdf(str(SPIN_URDF)).nq == 1
    import yourdfpy

    assert len(yourdfpy.URDF.load(str(SPIN_URDF), load_meshes=False).actuated_joints) == 1
    text = SPIN_URDF.read_text()
    for old, new, msg in [
        ('geometric_stiffening="true"', 'geometric_stiffening="maybe"', "geometric_stiffening: must be a boolean"),
        ('stretch="true"', 'stretch="false"', "geometric_stiffening: needs the stretch mode"),
        ('n_bending="3"', 'n_bending="3" n_stretch="9"', "n_stretch: must be an integer 1..6"),
    ]:
        p = tmp_path / "b.urdf"
        p.write_text(text.replace(old, new))
        with pytest.raises(InputError, match=msg) as e:
            read_beam_tags(p)
        assert "link 'beam'" in str(e.value) and "\n" not in str(e.value)
    p.write_text(text.replace('geometric_stiffening="true"', 'geometric_stiffening="false" n_stretch="2"'))
    arm = flexpin.FlexibleArm.from_urdf(p)
    assert not arm.links[0].beam.geometric_stiffening and arm.coordinate_names[-1] == "beam.stretch2"
