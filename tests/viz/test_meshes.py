"""flexpin.viz.meshes: package:// URIs resolved like Pinocchio / example-robot-data; a missing mesh
becomes a stand-in shape with one warning naming the file (no browser; see test_ur5_browser.py)."""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import pytest

import flexpin
from flexpin.viz.meshes import MissingMeshWarning, build_visual_model, package_dirs, resolve_uri
from flexpin.viz.meshes import collision_lib
from flexpin.viz.scene import arm_drawing

from _viz_runs import ur5_run

UR5_MESH = "package://example-robot-data/robots/ur_description/meshes/ur5/visual/base.dae"


def test_package_uris_resolve_on_the_ur5(ur5_urdf):
    p = resolve_uri(UR5_MESH, ur5_urdf)
    assert p is not None and p.is_file() and p.name == "base.dae"
    import example_robot_data

    robots = Path(example_robot_data.getModelPath("ur_description/urdf/ur5_robot.urdf")).resolve()
    assert robots in package_dirs(ur5_urdf)
    # the package found through example-robot-data's model folder alone (URDF elsewhere)
    assert resolve_uri(UR5_MESH, "/nonexistent/x.urdf") == p
    assert resolve_uri("package://no-such-package/a.dae", ur5_urdf) is None


def test_ros_package_path_is_searched(tmp_path, monkeypatch):
    pkg = tmp_path / "share" / "mypkg" / "meshes"
    pkg.mkdir(parents=True)
    (pkg / "m.stl").write_text("solid x\nendsolid x\n")
    monkeypatch.setenv("ROS_PACKAGE_PATH", str(tmp_path / "share"))
    assert resolve_uri("package://mypkg/meshes/m.stl", "/elsewhere/r.urdf") == (pkg / "m.stl").resolve()


def test_ur5_drawing_has_every_mesh(ur5_flex):
    with warnings.catch_warnings():
        warnings.simplefilter("error", MissingMeshWarning)
        d = arm_drawing(ur5_flex)
    assert {v.link for v in d.visuals} >= {"base_link", "shoulder_link", "upper_arm_link", "wrist_3_link"}
    assert all(v.geometry.meshPath.endswith(".dae") for v in d.visuals)
    assert [b.link for b in d.booms] == ["forearm_link"]


def test_missing_mesh_becomes_a_cylinder_with_one_warning(ur5_urdf, tmp_path):
    """A copy of the UR5 URDF whose wrist-1 mesh names a file that does not exist."""
    text = Path(ur5_urdf).read_text()
    bad = "package://example-robot-data/robots/ur_description/meshes/ur5/visual/NO_SUCH_wrist1.dae"
    text = text.replace("package://example-robot-data/robots/ur_description/meshes/ur5/visual/wrist1.dae", bad)
    # the copy lives outside example-robot-data's tree: its other meshes resolve through getModelPath
    urdf = tmp_path / "ur5_broken.urdf"
    urdf.write_text(text)
    import pinocchio as pin

    model = pin.buildModelFromUrdf(str(urdf))
    with pytest.warns(MissingMeshWarning) as rec:
        gm = build_visual_model(model, urdf)
    assert len(rec) == 1 and "NO_SUCH_wrist1.dae" in str(rec[0].message)
    coal = collision_lib()
    wrist = [g for g in gm.geometryObjects if model.frames[g.parentFrame].name == "wrist_1_link"]
    assert len(wrist) == 1 and isinstance(wrist[0].geometry, coal.Cylinder)
    # its length: from the link origin to the next joint (wrist_2_joint, 0.093 m along y)
    assert 2 * wrist[0].geometry.halfLength == pytest.approx(0.093, rel=1e-3)
    others = [g for g in gm.geometryObjects if g not in wrist]
    assert all(re.search(r"\.dae$", g.meshPath) for g in others)


def test_unreadable_urdf_is_an_input_error(tmp_path):
    import pinocchio as pin

    f = tmp_path / "bad.urdf"
    f.write_text("<robot name='x'><link name='a'>")
    with pytest.raises(flexpin.InputError):
        build_visual_model(pin.Model(), f)


def test_view_of_a_ur5_run_writes_a_page(ur5_urdf, tmp_path, capsys):
    """The failure of the issue ('cannot read visuals ... base.dae could not be found') is gone."""
    from flexpin.cli import main

    run = flexpin.save_result(ur5_run(ur5_urdf), tmp_path / "ur5.npz")
    assert main(["view", str(run), "--html", str(tmp_path / "ur5.html"), "--strain"]) == 0
    assert "wrote" in capsys.readouterr().out
    assert (tmp_path / "ur5.html").stat().st_size > 1_000_000  # the DAE meshes are inlined
