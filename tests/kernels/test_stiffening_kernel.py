"""Geometric stiffening and gravity in the compiled kernels, against the fine Pinocchio path and
finite differences.

* chain_state_terms (compiled chain RNEA with gravity, plus the stiffening force) equals the fine
  Pinocchio model's M, n (its nonLinearEffects with model.gravity, plus the numpy force);
* the kernel's tangent stiffness equals FlexibleArm.tangent_stiffness;
* the closed-loop Jacobian (compiled and Python paths) equals central differences of f, so the
  stiffening tangent and gravity's RNEA derivatives are in it;
* the rigid chain's gravity torques are Pinocchio's rnea(q, 0, 0).
"""

from dataclasses import replace

import numpy as np
import pinocchio as pin
import pytest

import flexpin
from flexpin._kernels import plant as PK
from flexpin.model.packing import chain_data
from flexpin.model.urdf_tags import read_beam_tags
from flexpin.sim.closed_loop import _ClosedLoop

from conftest import random_state, rel_err

GRAVITY = [0.0, 0.0, -9.81]


@pytest.fixture(scope="module")
def arm_gs(srms_urdf):
    """The SRMS on the ground (g along −z) with stiffening on both booms (two axial modes on
    link3), the paper's payload."""
    beams = read_beam_tags(srms_urdf)
    beams = {
        "link2": replace(beams["link2"], geometric_stiffening=True),
        "link3": replace(beams["link3"], geometric_stiffening=True, n_stretch=2),
    }
    return flexpin.FlexibleArm.from_urdf(srms_urdf, flexible=beams, payload=flexpin.Payload.paper(), gravity=GRAVITY)


def _strained(arm, rng):
    q, v = random_state(arm, rng, theta_scale=1.0, elastic_energy=50.0, rate=0.05)
    return q, v


def test_state_terms_equal_the_fine_model(arm_gs, rng):
    assert chain_data(arm_gs).ngeo == 2
    beams = {lk.name: replace(lk.beam, geometric_stiffening=False) for lk in arm_gs.links}
    plain = flexpin.FlexibleArm.from_urdf(arm_gs.urdf_path, flexible=beams, payload=arm_gs.payload)
    for _ in range(3):
        q, v = _strained(arm_gs, rng)
        M, n, rho, rho_dot = arm_gs._state_terms(q, v)
        arm_gs.compiled_dynamics = False
        try:
            Mf, nf, rhof, rho_dotf = arm_gs._state_terms(q, v)
        finally:
            arm_gs.compiled_dynamics = True
        assert rel_err(M, Mf) < 1e-12
        assert rel_err(n, nf) < 1e-11
        assert rel_err(rho, rhof) < 1e-12 and rel_err(rho_dot, rho_dotf) < 1e-11
        # and n holds the stiffening force and gravity: against the same arm without either
        extra = arm_gs.geometric_force(q) + arm_gs.gravity_forces(q)
        assert np.abs(arm_gs.geometric_force(q)).max() > 1e-3 * np.abs(n).max()
        assert rel_err(n - plain._state_terms(q, v)[1], extra) < 1e-9


def test_tangent_kernel_equals_python(arm_gs, rng):
    cd = chain_data(arm_gs)
    for _ in range(3):
        q, _ = _strained(arm_gs, rng)
        K = np.ascontiguousarray(arm_gs.stiffness)
        assert rel_err(PK.tangent_stiffness(cd, K, q), arm_gs.tangent_stiffness(q)) < 1e-13
    plain = flexpin.srms()
    K = np.ascontiguousarray(plain.stiffness)
    assert PK.tangent_stiffness(chain_data(plain), K, np.ones(plain.nq)) is K


def test_rigid_chain_gravity_torques(srms_urdf, rng):
    arm = flexpin.FlexibleArm.from_urdf(srms_urdf, flexible=False, gravity=GRAVITY)
    model = pin.buildModelFromUrdf(str(srms_urdf))  # Pinocchio's default gravity: (0, 0, −9.81)
    data = model.createData()
    for _ in range(3):
        q = rng.uniform(-2, 2, 6)
        _, n, _, _ = arm._state_terms(q, np.zeros(6))
        ref = pin.rnea(model, data, q, np.zeros(6), np.zeros(6))
        np.testing.assert_allclose(n, ref, rtol=0, atol=1e-11 * np.abs(ref).max())


@pytest.mark.parametrize("compiled", [False, True])
def test_closed_loop_jacobian_against_finite_differences(arm_gs, rng, compiled):
    """∂f/∂x of the closed loop (joint PD on the paper's path) against central differences of
    f: the q-columns carry K + ∂²V_geo/∂q² and gravity's RNEA derivatives."""
    traj = flexpin.CycloidalTrajectory.paper(arm_gs.rigid)
    ctrl = flexpin.JointPDController(traj, 2e5, 2e6)
    cl = _ClosedLoop(arm_gs, ctrl)
    if compiled:
        cl.use_compiled(ctrl._law_data())
    q, v = _strained(arm_gs, rng)
    x = np.concatenate([q, v])
    t = 6.0
    J = cl.jacobian_and_time_derivative(t, x)[0]
    n = arm_gs.nq
    fd = np.empty((x.size, n))
    for i in range(n):
        h = 1e-6 * max(1.0, abs(x[i]))
        e = np.zeros(x.size)
        e[i] = h
        fd[:, i] = (cl(t, x + e) - cl(t, x - e)) / (2 * h)
    # the stiffening tangent is a real part of these columns
    Kg = arm_gs.tangent_stiffness(q) - arm_gs.stiffness
    assert np.abs(Kg).max() > 1e-4 * np.abs(arm_gs.stiffness).max()
    np.testing.assert_allclose(J[:, :n], fd, rtol=0, atol=1e-6 * np.abs(fd).max())
