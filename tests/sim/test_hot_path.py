"""The integrator's hot path (fused Pinocchio passes, compiled kernels) equals the checked API.

Every shortcut taken for speed — CRBA in the WORLD convention standing in for a kinematics pass,
the tip derivatives read from the RNEA-derivatives pass, numba kernels for the modal projection
and the 3-2-1 angles, the controller-only ∂f/∂t, the cached evaluation reused by the Jacobian —
is compared here with the slow, independent path it replaces.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from numpy.testing import assert_allclose

import flexpin
from flexpin.errors import SingularityError
from flexpin.sim.closed_loop import _ClosedLoop


@pytest.fixture(scope="module")
def arm():
    return flexpin.srms(payload=flexpin.Payload.paper())


def _states(arm, k, scale=0.1, seed=0):
    rng = np.random.default_rng(seed)
    for _ in range(k):
        yield rng.normal(size=arm.nq) * scale, rng.normal(size=arm.nq) * scale


def test_state_terms_equal_the_public_dynamics(arm):
    for q, v in _states(arm, 4):
        # leave unrelated kinematics in data: the fused pass must not depend on it
        pin.forwardKinematics(arm.model, arm.data, np.zeros(arm.model.nq), np.ones(arm.model.nv))
        M, n, rho, rho_dot = arm._state_terms(q, v)
        M_ref = arm.mass_matrix(q)
        assert_allclose(M, M_ref, rtol=0, atol=1e-14 * np.abs(M_ref).max())
        n_ref = arm.bias(q, v) + arm.damping @ v + arm.stiffness @ q
        assert_allclose(n, n_ref, rtol=0, atol=1e-13 * np.abs(n_ref).max())
        r, rd = arm.tip_state(q, v)
        assert_allclose(rho, r, rtol=0, atol=1e-13)
        assert_allclose(rho_dot, rd, rtol=0, atol=1e-13)
        tau = np.linspace(-1e5, 1e5, arm.n_joints)
        a = np.linalg.solve(M, np.r_[tau, np.zeros(arm.n_modes)] - n)
        a_ref = arm.forward_dynamics(q, v, tau)
        # two solves with M's that agree to round-off differ by up to cond(M)·ε (cond ≈ 1e7 here)
        bound = 10 * np.linalg.cond(M) * np.finfo(float).eps * np.abs(a_ref).max()
        assert np.abs(a - a_ref).max() <= bound


def test_tip_derivatives_from_the_rnea_pass_equal_the_kinematics_derivatives(arm):
    T = arm.T
    for q, v in _states(arm, 3, seed=1):
        rho, rho_dot, J, drd = arm.tip_state_derivatives(q, v)  # forward-kinematics derivatives
        pin.forwardKinematics(arm.model, arm.data, np.zeros(arm.model.nq), np.ones(arm.model.nv))
        pin.computeRNEADerivatives(arm.model, arm.data, T @ q, T @ v, T @ np.ones(arm.nq))
        J2, drd2 = arm._tip_derivatives_after_rnea(rho)
        J3, drd3 = arm._tip_derivatives_after_rnea_numpy(rho)
        for a, b in ((J2, J), (J3, J)):
            assert_allclose(a, b, rtol=0, atol=1e-13 * max(1.0, np.abs(b).max()))
        # ∂ρ̇/∂q holds a central difference (step 1e-6) of P_t⁻¹(ψ) ν: round-off ≈ ε|ν|/1e-6 ≈ 1e-10
        for a, b in ((drd2, drd), (drd3, drd)):
            assert_allclose(a, b, rtol=0, atol=1e-9 * max(1.0, np.abs(b).max()))


def test_compiled_rho_rates_equal_the_numpy_formula(arm):
    kin = arm.rigid
    rng = np.random.default_rng(2)
    for _ in range(6):
        th, thd, thdd = rng.normal(size=(3, kin.n))
        for a, b in zip(kin._rho_derivatives(th, thd, thdd), kin._rho_derivatives_numpy(th, thd, thdd)):
            assert_allclose(a, b, rtol=1e-13, atol=1e-13)


def test_trajectory_at_rest_is_the_rest_pose_and_read_only(arm):
    traj = flexpin.CycloidalTrajectory.paper(arm.rigid)
    d1, d2 = traj(25.0), traj(31.0)
    rho, rho_dot, rho_ddot = arm.rigid.rho_derivatives(traj.theta_final, np.zeros(6), np.zeros(6))
    assert_allclose(d1.rho, rho, rtol=0, atol=1e-15)
    assert_allclose(d2.rho_dot, 0.0, atol=1e-15)
    assert_allclose(d2.rho_ddot, 0.0, atol=1e-15)
    with pytest.raises(ValueError):
        d1.rho[0] = 1.0  # shared between instants: must not be writable
    assert_allclose(traj(-1.0).rho, arm.rigid.F(np.zeros(6)), atol=1e-15)


def test_fused_pass_still_reports_the_euler_singularity():
    from flexpin._kernels import plant as _kernels

    R = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])  # ψ2 = π/2
    assert np.all(np.isnan(_kernels.rho_of(R, np.zeros(3))[3:]))
    rigid = flexpin.srms(flexible=False)
    q = np.zeros(rigid.nq)
    q[0] = np.pi / 2  # at the zero pose the first joint pitches the tip: ψ2 = θ1
    with pytest.raises(SingularityError):
        rigid.tip_pose(q)
    with pytest.raises(SingularityError, match="singularity"):
        rigid._state_terms(q, np.zeros(rigid.nq))


@pytest.fixture(scope="module")
def adaptive_loop(arm):
    from flexpin.experiment.cases import _design_gains

    traj = flexpin.CycloidalTrajectory.paper(arm.rigid)
    gains = _design_gains(None, arm.payload, traj)
    ctrl = flexpin.make_controller("adaptive", arm.rigid, traj, gains, a=arm.payload.params)
    return _ClosedLoop(arm, ctrl)


def _x(arm, loop, seed):
    rng = np.random.default_rng(seed)
    return np.concatenate(
        [
            rng.normal(size=arm.nq) * 0.02 + np.r_[np.full(6, 0.1), np.zeros(arm.n_modes)],
            rng.normal(size=arm.nq) * 0.02,
            arm.payload.params * 0.5,
        ]
    )


def test_time_derivative_of_the_closed_loop_by_central_differences(arm, adaptive_loop):
    loop = adaptive_loop
    x = _x(arm, loop, 3)
    for t in (3.0, 12.5):
        _, dfdt = loop.jacobian_and_time_derivative(t, x)
        h = 1e-5
        ref = (loop(t + h, x) - loop(t - h, x)) / (2 * h)
        assert np.linalg.norm(dfdt - ref) <= 1e-5 * np.linalg.norm(ref)
    # the plant is autonomous: at rest after the manoeuvre nothing depends on t
    _, dfdt = loop.jacobian_and_time_derivative(25.0, x)
    assert_allclose(dfdt, 0.0, atol=0)


def test_jacobian_reusing_the_cached_evaluation_equals_a_fresh_one(arm, adaptive_loop):
    loop = adaptive_loop
    x = _x(arm, loop, 4)
    loop(2.0, x)  # cache the evaluation at (2, x)
    J1, d1 = loop.jacobian_and_time_derivative(2.0, x)
    loop(2.0, x + 1e-3)  # cache something else
    J2, d2 = loop.jacobian_and_time_derivative(2.0, x.copy())
    assert_allclose(J1, J2, rtol=0, atol=1e-12 * np.abs(J2).max())
    assert_allclose(d1, d2, rtol=0, atol=1e-12 * max(1.0, np.abs(d2).max()))


def test_cache_is_not_fooled_by_a_state_array_modified_in_place(arm, adaptive_loop):
    loop = adaptive_loop
    x = _x(arm, loop, 5)
    x_other = _x(arm, loop, 6)
    loop(2.0, x)
    x[:] = x_other  # the caller reuses its buffer
    J1, _ = loop.jacobian_and_time_derivative(2.0, x)
    loop._last = None
    J2, _ = loop.jacobian_and_time_derivative(2.0, x_other.copy())
    assert_allclose(J1, J2, rtol=0, atol=1e-12 * np.abs(J2).max())


# ---------------------------------------------------------------- every kind of torque law
def _laws(arm):
    from flexpin.experiment.cases import _design_gains

    traj = flexpin.CycloidalTrajectory.paper(arm.rigid)
    gains = _design_gains(None, arm.payload, traj)

    def callable_pd(t, q, v):
        th, thd, _ = traj.joint(t)
        return 2e5 * (th - q[:6]) + 2e6 * (thd - v[:6]) - 1e3 * q[6:12] @ np.ones((6, 6))

    def meddling(t, q, v):
        # a torque law that uses Pinocchio on the arm's own data (a truth-side law may)
        pin.computeRNEADerivatives(
            arm.model, arm.data, np.zeros(arm.model.nq), np.ones(arm.model.nv), np.ones(arm.model.nv)
        )
        return callable_pd(t, q, v)

    out = {
        name: flexpin.make_controller(name, arm.rigid, traj, gains, a=arm.payload.params)
        for name in ("pd", "fixed", "adaptive")
    }
    out["fixed_as_printed"] = flexpin.FixedParameterController(
        arm.rigid, traj, gains, a=arm.payload.params, eq30="as_printed"
    )
    out["joint_pd"] = flexpin.JointPDController(traj, 2e5, 2e6)
    out["callable"] = callable_pd
    out["meddling_callable"] = meddling
    return out


@pytest.mark.parametrize(
    "law", ["pd", "fixed", "adaptive", "fixed_as_printed", "joint_pd", "callable", "meddling_callable"]
)
def test_closed_loop_jacobian_blocks_against_central_differences(arm, law):
    """Each block of ∂f/∂x (rows q̈, ż; columns q, q̇, z) and ∂f/∂t against central differences,
    each relative to its own size, for every kind of torque law."""
    from flexpin.sim.simulation import _as_controller

    loop = _ClosedLoop(arm, _as_controller(_laws(arm)[law]))
    rng = np.random.default_rng(8)
    n, nz = arm.nq, loop.nz
    x = np.concatenate(
        [
            rng.normal(size=n) * 0.02 + np.r_[np.full(6, 0.1), np.zeros(arm.n_modes)],
            rng.normal(size=n) * 0.02,
            arm.payload.params * 0.5 if nz else np.zeros(0),
        ]
    )
    t = 6.0
    loop(t, x)
    J, dfdt = loop.jacobian_and_time_derivative(t, x)
    Jfd = np.zeros_like(J)
    for i in range(x.size):
        # f is linear in the controller states (τ in â, ż independent of â), so a central
        # difference is exact for any step there: a larger one keeps the reference clear of the
        # round-off of q̈ = M⁻¹(Bτ − n), whose n carries ~1e7 N of stretch force in this state
        h = (1e-2 if i >= 2 * n else 1e-4) * max(1.0, abs(x[i]))
        e = np.zeros(x.size)
        e[i] = h
        Jfd[:, i] = (loop(t, x + e) - loop(t, x - e)) / (2 * h)
    ht = 1e-4
    dfdt_fd = (loop(t + ht, x) - loop(t - ht, x)) / (2 * ht)
    rows = {"qdd": slice(n, 2 * n), "zdot": slice(2 * n, 2 * n + nz)}
    cols = {"q": slice(0, n), "v": slice(n, 2 * n), "z": slice(2 * n, 2 * n + nz)}
    for rn, r in rows.items():
        for cn, c in cols.items():
            A, B = J[r, c], Jfd[r, c]
            if B.size == 0 or not np.abs(B).max() > 0:
                continue
            # analytic against central differences with h = 1e-4: truncation ~1e-8 relative
            assert np.abs(A - B).max() <= 1e-5 * np.abs(B).max(), (rn, cn, np.abs(A - B).max() / np.abs(B).max())
    assert_allclose(J[:n, n : 2 * n], np.eye(n), atol=0)
    assert np.abs(dfdt - dfdt_fd).max() <= 1e-5 * max(np.abs(dfdt_fd).max(), 1e-12)


def test_wrong_sized_torque_is_a_clear_error(arm):
    from flexpin.errors import InputError

    for bad in (lambda t, q, v: np.zeros(5), lambda t, q, v: np.zeros(arm.nq), lambda t, q, v: 0.0):
        with pytest.raises(InputError, match="torque.*shape"):
            flexpin.simulate(arm, bad, 0.1)


def test_trajectory_through_the_euler_singularity_raises(arm):
    traj = flexpin.CycloidalTrajectory(flexpin.srms(flexible=False).rigid, [np.pi, 0, 0, 0, 0, 0], 20.0)
    with pytest.raises(SingularityError):
        traj(10.0)  # θ1 = π/2 mid-way: ψ2 = π/2


def test_hot_path_without_the_world_convention_matches(arm):
    """The fallback for Pinocchio bindings whose crba takes no convention (an extra kinematics pass)."""
    q, v = next(_states(arm, 1, seed=9))
    ref = arm._state_terms(q, v)
    arm._crba_world = False
    try:
        pin.forwardKinematics(arm.model, arm.data, np.zeros(arm.model.nq), np.ones(arm.model.nv))
        alt = arm._state_terms(q, v)
    finally:
        arm._crba_world = True
    for a, b in zip(alt, ref):
        assert_allclose(a, b, rtol=0, atol=1e-14 * max(1.0, np.abs(b).max()))
