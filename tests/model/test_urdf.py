"""urdf/srms.urdf against SPEC §2–§4, parsed independently by yourdfpy and by Pinocchio."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import yourdfpy

import flexpin

REPO = Path(__file__).resolve().parents[2]
JOINTS = ["shoulder_yaw", "shoulder_pitch", "elbow_pitch", "wrist_pitch", "wrist_yaw", "wrist_roll"]
LINKS = ["link1", "link2", "link3", "link4", "link5", "link6"]
# SPEC §2 and §3, typed in from the tables
SPEC_AXES = [(0, 1, 0), (0, 0, 1), (0, 0, 1), (0, 0, 1), (0, 1, 0), (1, 0, 0)]
SPEC_OFFSETS = [0.0, 0.900, 6.370, 7.060, 0.473, 0.0]
SPEC_RIGID = {  # mass, principal inertia about the COM
    "link1": (36.82, (1.28, 1.62, 0.68)),
    "link4": (9.72, (0.10, 0.46, 0.46)),
    "link5": (52.66, (0.47, 5.37, 5.37)),
    "link6": (51.83, (2.18, 4.37, 3.24)),
}
SPEC_COM_X = {"link1": 0.45, "link5": 0.0, "link6": 1.397 / 2}  # "COM at mid-link", "zero length"


@pytest.fixture(scope="module")
def yurdf(srms_urdf):
    return yourdfpy.URDF.load(str(srms_urdf), build_scene_graph=False, load_meshes=False)


@pytest.fixture(scope="module")
def pmodel(srms_urdf):
    return pin.buildModelFromUrdf(str(srms_urdf))


def test_packaged_urdf_is_the_repository_file(srms_urdf):
    assert Path(srms_urdf).read_text() == (REPO / "urdf" / "srms.urdf").read_text()


def test_urdf_is_what_the_generator_writes():
    """The URDF is generated; a hand edit (or a stale file) would make the two disagree."""
    spec = importlib.util.spec_from_file_location("make_srms_urdf", REPO / "scripts" / "make_srms_urdf.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.build() == (REPO / "urdf" / "srms.urdf").read_text()


def test_yourdfpy_parses_cleanly(yurdf):
    assert yurdf.validate()
    assert [j for j in yurdf.joint_map if yurdf.joint_map[j].type == "revolute"] == JOINTS
    assert yurdf.joint_map["ee_fixed"].type == "fixed"


def test_total_link_mass_is_411_kg(yurdf, pmodel):
    """The paper's 411 kg to its three significant figures.  Booms are ρA·L, so the exact sum
    is 410.995 kg: assert that number (round-off 1e-9) and that it rounds to 411."""
    m_y = sum(yurdf.link_map[n].inertial.mass for n in LINKS)
    m_p = sum(pmodel.inertias[j].mass for j in range(1, pmodel.njoints))
    spec = sum(v[0] for v in SPEC_RIGID.values()) + 25.0782 * 6.37 + 14.1950 * 7.06
    assert m_y == pytest.approx(spec, abs=1e-9)
    assert m_p == pytest.approx(m_y, abs=1e-9)
    assert round(m_y) == 411 and abs(m_y - 411.0) < 0.5
    assert flexpin.srms(flexible=False).total_link_mass == pytest.approx(m_y, abs=1e-9)


def test_pinocchio_and_yourdfpy_agree_on_masses_and_inertias(yurdf, pmodel):
    """Same numbers through two parsers: mass, COM and rotational inertia about the COM."""
    for n in LINKS:
        j = pmodel.getJointId(JOINTS[LINKS.index(n)])
        Y = yurdf.link_map[n].inertial
        P = pmodel.inertias[j]
        assert P.mass == pytest.approx(Y.mass, rel=1e-14)
        np.testing.assert_allclose(P.lever, Y.origin[:3, 3], rtol=0, atol=1e-14)
        R = Y.origin[:3, :3]
        np.testing.assert_allclose(P.inertia, R @ Y.inertia @ R.T, rtol=1e-14, atol=1e-14)


def test_pinocchio_and_yourdfpy_agree_on_joint_axes_and_offsets(yurdf, pmodel):
    """Joint axes (Pinocchio: angular part of the joint's LOCAL motion subspace) and offsets,
    both equal to SPEC §2."""
    data = pmodel.createData()
    q0 = np.zeros(pmodel.nq)
    for k, name in enumerate(JOINTS):
        j = pmodel.getJointId(name)
        J = pin.computeJointJacobian(pmodel, data, q0, j)  # LOCAL frame of joint j
        axis_pin = J[3:, pmodel.idx_vs[j]]
        np.testing.assert_allclose(J[:3, pmodel.idx_vs[j]], 0.0, atol=1e-15)
        Y = yurdf.joint_map[name]
        np.testing.assert_allclose(axis_pin, Y.axis, rtol=0, atol=1e-15)
        np.testing.assert_allclose(axis_pin, SPEC_AXES[k], rtol=0, atol=1e-15)
        np.testing.assert_allclose(pmodel.jointPlacements[j].homogeneous, Y.origin, rtol=0, atol=1e-15)
        np.testing.assert_allclose(Y.origin[:3, 3], [SPEC_OFFSETS[k], 0, 0], rtol=0, atol=1e-15)
    ee = pmodel.getFrameId("ee")
    np.testing.assert_allclose(pmodel.frames[ee].placement.translation, [1.397, 0, 0], rtol=0, atol=1e-15)
    assert pmodel.frames[ee].parentJoint == pmodel.getJointId("wrist_roll")


def test_rigid_links_match_spec_table(yurdf):
    for n, (m, I) in SPEC_RIGID.items():
        Y = yurdf.link_map[n].inertial
        assert Y.mass == m
        np.testing.assert_array_equal(Y.inertia, np.diag(I))
        if n in SPEC_COM_X:
            assert Y.origin[0, 3] == pytest.approx(SPEC_COM_X[n], abs=1e-15)


@pytest.mark.parametrize("link", ["link2", "link3"])
def test_boom_inertia_is_the_uniform_beam(yurdf, link):
    """Links 2–3: mass ρA·L, COM at L/2, transverse m L²/12 about the COM, axial ρJ·L, with the
    beam of flexpin.srms_beams() (so q_e ≡ 0 is exactly the URDF's rigid model).  The URDF
    prints 12+ significant digits: rel 1e-12."""
    b = flexpin.srms_beams()[link]
    Y = yurdf.link_map[link].inertial
    m, L = b.rho_A * b.length, b.length
    assert Y.mass == pytest.approx(m, rel=1e-12)
    np.testing.assert_allclose(Y.origin[:3, 3], [L / 2, 0, 0], rtol=0, atol=1e-14)
    np.testing.assert_allclose(Y.origin[:3, :3], np.eye(3), atol=0)
    np.testing.assert_allclose(Y.inertia, np.diag([b.rho_J * L, m * L * L / 12, m * L * L / 12]), rtol=1e-12)
    # and the beam length is the distance to the outboard joint
    nxt = JOINTS[LINKS.index(link) + 1]
    assert np.linalg.norm(yurdf.joint_map[nxt].origin[:3, 3]) == pytest.approx(L, abs=1e-15)


def test_joint_limits_present_and_symmetric(yurdf, pmodel):
    for name in JOINTS:
        lim = yurdf.joint_map[name].limit
        assert lim.lower == -lim.upper and lim.upper > 0
        j = pmodel.getJointId(name)
        assert pmodel.upperPositionLimit[pmodel.idx_qs[j]] == pytest.approx(lim.upper)
