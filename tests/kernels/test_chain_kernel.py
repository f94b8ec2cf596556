"""The compiled chain dynamics (flexpin._kernels.chain) against the fine Pinocchio model.

Both compute the Lagrangian dynamics of the same discretisation (Gauss stations on ZYX joint
chains, the outboard joint on the deformed tip), one by Pinocchio's RNEA/CRBA on the 114-dof
fine model projected by T, the other by a world-frame Newton–Euler pass in the modal
coordinates: they must agree to rounding, at large elastic deflections too.
"""

import numpy as np
import pinocchio as pin
import pytest

import flexpin
from flexpin._kernels import chain as ck
from flexpin._kernels import rigid as rk
from flexpin._kernels import plant as _kernels
from flexpin._kernels.layouts import RigidChain
from flexpin.model.packing import chain_data, rigid_chain_data, rigid_view

from conftest import random_state, rel_err

TOL = 1e-12

# a generic chain: revolute z, an unaligned prismatic joint, revolute y, a rotated joint placement,
# and a flexible last link whose tip carries the end-effector frame (and the payload)
CHAIN_URDF = """<?xml version="1.0"?>
<robot name="chain">
  <link name="base"/>
  <link name="l1"><inertial><origin xyz="0.1 0 0.2"/><mass value="5"/>
    <inertia ixx="0.3" ixy="0.01" ixz="0" iyy="0.2" iyz="0.02" izz="0.1"/></inertial></link>
  <link name="l2"><inertial><origin xyz="0 0.1 0"/><mass value="3"/>
    <inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.05"/></inertial></link>
  <link name="l3"><inertial><origin xyz="0.75 0 0"/><mass value="8"/>
    <inertia ixx="0.02" ixy="0" ixz="0" iyy="1.6" iyz="0" izz="1.6"/></inertial></link>
  <link name="ee"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.3"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="j2" type="prismatic"><parent link="l1"/><child link="l2"/>
    <origin xyz="0.2 0 0.4" rpy="0.3 -0.2 0.5"/><axis xyz="0.6 0.8 0"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <joint name="j3" type="revolute"><parent link="l2"/><child link="l3"/>
    <origin xyz="0 0.1 0" rpy="0 0 0.4"/><axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="ee_fixed" type="fixed"><parent link="l3"/><child link="ee"/><origin xyz="1.5 0 0"/></joint>
</robot>
"""


@pytest.fixture(scope="module")
def chain_arm(tmp_path_factory):
    path = tmp_path_factory.mktemp("chain") / "chain.urdf"
    path.write_text(CHAIN_URDF)
    beam = flexpin.Beam(
        length=1.5, rho_A=3.0, EI_y=2e4, EI_z=3e4, EA=1e7, rho_J=0.01, GJ=1e4, n_bending=2, stretch=True, torsion=True
    )
    payload = flexpin.Payload(20.0, np.array([4.0, 1.0, -0.5]), np.diag([2.0, 3.0, 4.0]) + 0.1)
    return flexpin.FlexibleArm.from_urdf(path, "ee", {"l3": beam}, payload, n_quadrature=6)


def _reference(arm, q, v, a):
    """Fine-model RNEA projected on q, and the ee placement and LOCAL twist (Pinocchio)."""
    T, m, d = arm.T, arm.model, arm.data
    tau = arm._Tt @ pin.rnea(m, d, T @ q, T @ v, T @ a)
    pin.forwardKinematics(m, d, T @ q, T @ v, T @ a)
    Mf = pin.updateFramePlacement(m, d, arm.ee_id)
    nu = pin.getFrameVelocity(m, d, arm.ee_id, pin.LOCAL).vector
    nu_dot = pin.getFrameAcceleration(m, d, arm.ee_id, pin.LOCAL).vector
    return tau, Mf.rotation, Mf.translation, nu, nu_dot


def _check(arm, rng, n_states, elastic_energy):
    cd = chain_data(arm)
    assert cd is not None
    for _ in range(n_states):
        q, v = random_state(arm, rng, elastic_energy=elastic_energy, rate=0.3)
        a = rng.standard_normal(arm.nq)
        tau, R, p, nu, nu_dot = ck.inverse_dynamics(cd, q, v, a)
        tau_r, R_r, p_r, nu_r, nu_dot_r = _reference(arm, q, v, a)
        assert rel_err(tau, tau_r) < TOL
        np.testing.assert_allclose(R, R_r, rtol=0, atol=1e-14)
        np.testing.assert_allclose(p, p_r, rtol=0, atol=1e-13 * max(1.0, np.abs(p_r).max()))
        assert rel_err(nu, nu_r) < TOL
        assert rel_err(nu_dot, nu_dot_r) < TOL
        assert rel_err(ck.mass_matrix(cd, q), arm.mass_matrix(q)) < TOL
        # the velocity-only part is the fine model's bias h(q, v)
        assert rel_err(ck.inverse_dynamics(cd, q, v, np.zeros(arm.nq))[0], arm.bias(q, v)) < TOL
        # the LOCAL tip Jacobian in the chain's coordinates: the fine model's, times T
        pin.computeJointJacobians(arm.model, arm.data, arm.T @ q)
        pin.updateFramePlacement(arm.model, arm.data, arm.ee_id)
        J_r = pin.getFrameJacobian(arm.model, arm.data, arm.ee_id, pin.LOCAL) @ arm.T
        R_j, p_j, J = ck.tip_jacobian(cd, q)
        assert rel_err(J, J_r) < TOL
        np.testing.assert_allclose(R_j, R_r, rtol=0, atol=1e-14)
        np.testing.assert_allclose(p_j, p_r, rtol=0, atol=1e-13 * max(1.0, np.abs(p_r).max()))
        np.testing.assert_allclose(J @ v, nu_r, rtol=0, atol=TOL * np.abs(nu_r).max())  # ν = J q̇
        # the kinematics-only tip pass (the tip state of the measurement and the output samples)
        R_m, p_m, nu_m = ck.tip_motion(cd, q, v)
        np.testing.assert_allclose(R_m, R_r, rtol=0, atol=1e-14)
        np.testing.assert_allclose(p_m, p_r, rtol=0, atol=1e-13 * max(1.0, np.abs(p_r).max()))
        assert rel_err(nu_m, nu_r) < TOL
    return q


def test_srms_with_payload_matches_the_fine_model(arm, rng):
    """SRMS, 15 t payload: RNEA (with accelerations), M, h, tip placement, twist and Jacobian, 1e-12."""
    q = _check(arm, rng, 6, elastic_energy=1e4)
    # the states exercised the section-rotation trigonometry (slopes of order 1e-2 rad or more)
    assert np.abs(q[arm.n_joints :]).max() > 1e-2


def test_ur5_flexible_forearm_matches_the_fine_model(ur5_flex, rng):
    """UR5: joint placements with rotations, a flexible link in mid-chain."""
    _check(ur5_flex, rng, 4, elastic_energy=10.0)


def test_generic_chain_with_prismatic_joint_and_flexible_tip(chain_arm, rng):
    """Unaligned prismatic joint, rotated placements, ee frame and payload on a flexible tip."""
    cd = chain_data(chain_arm)
    assert list(cd.jtype) == [0, 1, 0]
    assert tuple(cd.ee) == (2, 1)  # the ee frame rides on the tip of the flexible link
    assert cd.tm[0] == pytest.approx(20.0)
    _check(chain_arm, rng, 6, elastic_energy=5.0)


def test_hot_path_terms_equal_the_pinocchio_path(arm, rng):
    """FlexibleArm._state_terms and _tip_state: compiled chain = fine Pinocchio model."""
    q, v = random_state(arm, rng, elastic_energy=1e3, rate=0.3)
    fast = arm._state_terms(q, v)
    fast_tip = arm._tip_state(q, v)
    arm.compiled_dynamics = False
    try:
        assert arm._chain is None
        ref = arm._state_terms(q, v)
        ref_tip = arm._tip_state(q, v)
    finally:
        arm.compiled_dynamics = True
    for a, b in zip(fast, ref):
        assert rel_err(a, b) < TOL
    for a, b in zip(fast_tip, ref_tip):
        assert rel_err(a, b) < TOL


def test_chain_state_terms_include_stiffness_and_damping(arm_damped, rng):
    """n = h + D q̇ + K q in the fused kernel."""
    a = arm_damped
    q, v = random_state(a, rng, elastic_energy=10.0)
    M, n, _, _ = _kernels.chain_state_terms(a._chain, a.stiffness, a.damping, q, v)
    assert rel_err(n, a.bias(q, v) + a.damping @ v + a.stiffness @ q) < TOL
    assert rel_err(M, a.mass_matrix(q)) < TOL


def test_branched_tree_keeps_the_pinocchio_path(tmp_path):
    """A tree (two children on one link) is not a chain: no compiled description."""
    urdf = CHAIN_URDF.replace('<link name="ee"/>', '<link name="ee"/><link name="side"/>').replace(
        "</robot>",
        '<joint name="js" type="revolute"><parent link="l1"/><child link="side"/>'
        '<axis xyz="1 0 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>',
    )
    path = tmp_path / "tree.urdf"
    path.write_text(urdf)
    arm = flexpin.FlexibleArm.from_urdf(path, "ee")
    assert arm._chain is None
    q = np.zeros(arm.nq)
    M, n, rho, _ = arm._state_terms(q, q)
    assert rel_err(M, arm.mass_matrix(q)) < TOL


def test_rigid_ee_motion_and_jacobian_match_pinocchio(rigid_srms, rng):
    """The rigid chain's end-effector placement, LOCAL twist, acceleration and Jacobian (the
    kernels behind the desired motion and the μ-tip law) equal Pinocchio's."""
    kin = rigid_srms.rigid if hasattr(rigid_srms, "rigid") else rigid_srms
    m, d, fid = kin.model, kin.data, kin.ee_id
    cd = rigid_chain_data(m, fid)
    for _ in range(5):
        q, v, a = rng.uniform(-2, 2, 6), rng.standard_normal(6), rng.standard_normal(6)
        R, p, nu, nu_dot = rk.rigid_ee_motion(cd, q, v, a)
        pin.forwardKinematics(m, d, q, v, a)
        Mf = pin.updateFramePlacement(m, d, fid)
        np.testing.assert_allclose(R, Mf.rotation, rtol=0, atol=1e-14)
        np.testing.assert_allclose(p, Mf.translation, rtol=0, atol=1e-13)
        assert rel_err(nu, pin.getFrameVelocity(m, d, fid, pin.LOCAL).vector) < TOL
        assert rel_err(nu_dot, pin.getFrameAcceleration(m, d, fid, pin.LOCAL).vector) < TOL
        p2, R2, Jb = rk.rigid_placement_and_jacobian(cd, q)
        pin.computeJointJacobians(m, d, q)
        pin.updateFramePlacement(m, d, fid)
        assert rel_err(Jb, pin.getFrameJacobian(m, d, fid, pin.LOCAL)) < TOL
        np.testing.assert_allclose(p2, p, rtol=0, atol=1e-13)


def test_rigid_view_serves_the_rigid_kernels_like_the_full_chain(rigid_srms, arm, rng):
    """The packed laws hand the rigid kernels a RigidChain (7 arrays instead of 26): the same
    arrays, and the same results to the last bit; a flexible chain has no rigid view."""
    kin = rigid_srms.rigid if hasattr(rigid_srms, "rigid") else rigid_srms
    cd = rigid_chain_data(kin.model, kin.ee_id)
    rv = rigid_view(cd)
    assert all(getattr(rv, f) is getattr(cd, f) for f in RigidChain._fields)
    for _ in range(3):
        q, v, a = rng.uniform(-2, 2, 6), rng.standard_normal(6), rng.standard_normal(6)
        for x, y in zip(rk.rigid_ee_motion(rv, q, v, a), rk.rigid_ee_motion(cd, q, v, a)):
            np.testing.assert_array_equal(x, y)
        for x, y in zip(rk.rigid_placement_and_jacobian(rv, q), rk.rigid_placement_and_jacobian(cd, q)):
            np.testing.assert_array_equal(x, y)
    with pytest.raises(ValueError, match="flexible links"):
        rigid_view(arm._chain)
