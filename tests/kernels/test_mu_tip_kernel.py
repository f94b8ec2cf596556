"""The compiled μ-tip kernels (flexpin._kernels.mu_tip) against the numpy reference code.

The controllers are built the way ``flexpin.experiment.run_case`` builds them; ``output`` and
``jacobian`` (compiled in the default configuration) must agree with ``_output_numpy`` and
``_jacobian_numpy`` to rounding, at random flexible-arm states, at times inside and outside the
manoeuvre [0, T] and with attitude errors beyond π (the angle-wrapping branch).
"""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

import flexpin
from flexpin import control as C
from flexpin.control import gains as G
from flexpin.control import payload_regressor as R
from flexpin.model import kinematics as K
from flexpin.experiment.cases import _design_gains
from flexpin.control.base import Measurement
from flexpin.model.payload import cross_op, mass_matrix_from_params
from flexpin.sim.closed_loop import _ClosedLoop

from conftest import random_state

pytest.importorskip("numba")
from flexpin._kernels import mu_tip as MK  # noqa: E402
from flexpin._kernels import tip_algebra as TA  # noqa: E402

NAMES = ["pd", "fixed", "adaptive"]
#: before, during, at the end of and after the 20 s manoeuvre
TIMES = [-2.5, 0.0, 3.7, 11.2, 20.0, 26.3]
RTOL = 1e-11


@pytest.fixture(scope="module")
def design(arm):
    traj = flexpin.CycloidalTrajectory.paper(arm.rigid)
    return traj, _design_gains(None, arm.payload, traj)


def _controller(name, arm, design, **kw):
    traj, g = design
    if kw:
        return C.CONTROLLERS[name](arm, traj, g, **kw)
    return C.make_controller(name, arm, traj, g)


def _z(name, arm, rng):
    if name != "adaptive":
        return np.zeros(0)
    return G._estimate_scale(arm.payload.params) * rng.uniform(-1.5, 1.5, 10)


def _assert_close(a, b, what):
    assert a.shape == b.shape, what
    if b.size:
        np.testing.assert_allclose(a, b, rtol=RTOL, atol=1e-13 * np.abs(b).max(), err_msg=what)


def _compare(ctrl, t, y, z):
    assert ctrl._uses_kernel()
    for k, (a, b) in enumerate(zip(ctrl.output(t, y, z), ctrl._output_numpy(t, y, z))):
        _assert_close(a, b, f"output[{k}] at t = {t}")
    for k, (a, b) in enumerate(zip(ctrl.jacobian(t, y, z), ctrl._jacobian_numpy(t, y, z))):
        _assert_close(a, b, f"jacobian[{k}] at t = {t}")


# ---------------------------------------------------------------- the controllers
@pytest.mark.parametrize("name", NAMES)
def test_kernel_matches_numpy_at_random_states(arm, design, name):
    rng = np.random.default_rng(11)
    ctrl = _controller(name, arm, design)
    loop = _ClosedLoop(arm, ctrl)
    for t in TIMES:
        q, v = random_state(arm, rng, theta_scale=0.5, rate=0.05)
        _compare(ctrl, t, loop.measurement(q, v), _z(name, arm, rng))


@pytest.mark.parametrize("name", NAMES)
def test_kernel_matches_numpy_with_attitude_error_beyond_pi(arm, design, name):
    """ρ̃_μ[3:] beyond ±π takes the wrapped form of the errors; both paths must take it."""
    rng = np.random.default_rng(12)
    ctrl = _controller(name, arm, design)
    loop = _ClosedLoop(arm, ctrl)
    for t, jump in [(5.0, [4.0, 0.0, 0.0]), (14.0, [0.0, -0.5, -3.6]), (30.0, [-7.0, 0.3, 6.5])]:
        q, v = random_state(arm, rng, theta_scale=0.5, rate=0.05)
        y = loop.measurement(q, v)
        y = Measurement(y.theta, y.theta_dot, y.rho + np.r_[0.0, 0.0, 0.0, jump], y.rho_dot)
        e = ctrl.mu * y.rho + (1 - ctrl.mu) * arm.rigid.F(y.theta) - ctrl._desired(t)[0]
        assert np.abs(e[3:]).max() > math.pi  # the branch is exercised
        _compare(ctrl, t, y, _z(name, arm, rng))
        tm = ctrl.terms(t, y, _z(name, arm, rng))
        assert np.abs(tm.rho_tilde_mu[3:]).max() <= math.pi * (1 + 1e-12)


def test_adaptive_kernel_at_zero_estimate_and_on_the_path(arm, design):
    """â(0) = 0 (the paper's start) and a measurement exactly on the desired path."""
    traj, _ = design
    ctrl = _controller("adaptive", arm, design)
    th, thd, _ = traj.joint(6.0)
    rho, rho_dot = arm.rigid.F(th), arm.rigid.J_theta(th) @ thd
    y = Measurement(th, thd, rho, rho_dot)
    _compare(ctrl, 6.0, y, ctrl.initial_state())
    _compare(ctrl, 6.0, y, arm.payload.params.copy())


def test_fixed_kernel_follows_a(arm, design):
    """The fixed law reads ``a`` at every call (as ``a_hat_of`` does)."""
    rng = np.random.default_rng(13)
    ctrl = _controller("fixed", arm, design, a=arm.payload.params * 0.5)
    q, v = random_state(arm, rng, theta_scale=0.5)
    y = _ClosedLoop(arm, ctrl).measurement(q, v)
    _compare(ctrl, 8.0, y, np.zeros(0))
    ctrl.a = arm.payload.params * 1.5
    _compare(ctrl, 8.0, y, np.zeros(0))


def test_other_configurations_keep_the_numpy_code(arm, design):
    rng = np.random.default_rng(14)
    ctrl = _controller("fixed", arm, design, P_t_of="rho")
    assert not ctrl._uses_kernel() and not ctrl._output_compiled()
    q, v = random_state(arm, rng, theta_scale=0.5)
    y = _ClosedLoop(arm, ctrl).measurement(q, v)
    for a, b in zip(ctrl.output(4.0, y, np.zeros(0)), ctrl._output_numpy(4.0, y, np.zeros(0))):
        np.testing.assert_array_equal(a, b)


def test_eq30_as_printed_output_is_compiled_and_equals_numpy(arm, design):
    """The diagnostic law (eq. 30 with the paper's typography): compiled output, numpy reference
    (its analytic Jacobian is checked against central differences in test_control)."""
    rng = np.random.default_rng(16)
    ctrl = _controller("fixed", arm, design, eq30="as_printed")
    assert ctrl._output_compiled() and not ctrl._uses_kernel()
    for t in (4.0, 13.0, 26.0):
        q, v = random_state(arm, rng, theta_scale=0.5)
        y = _ClosedLoop(arm, ctrl).measurement(q, v)
        tau, _ = ctrl.output(t, y, np.zeros(0))
        ref, _ = ctrl._output_numpy(t, y, np.zeros(0))
        np.testing.assert_allclose(tau, ref, rtol=1e-11, atol=1e-13 * np.abs(ref).max())
        # and it is not the default law at the same state
        tau_default, _ = _controller("fixed", arm, design).output(t, y, np.zeros(0))
        assert np.abs(tau - tau_default).max() > 1e-6 * np.abs(tau_default).max()


def test_no_recompilation_at_rest_or_for_a_slice_of_the_state(arm, design):
    """Desired values at rest are read-only in the trajectory; z may be a slice of the ODE state.
    Neither may add a compiled specialisation (a cold-cache compile mid-run)."""
    rng = np.random.default_rng(15)
    ctrl = _controller("adaptive", arm, design)
    q, v = random_state(arm, rng, theta_scale=0.5)
    y = _ClosedLoop(arm, ctrl).measurement(q, v)
    x = np.concatenate([q, v, _z("adaptive", arm, rng)])
    z = x[2 * arm.nq :]
    ctrl.output(5.0, y, z)
    ctrl.jacobian(5.0, y, z)
    n_out, n_jac = len(MK.mu_tip_output.signatures), len(MK.mu_tip_jacobian.signatures)
    for t in (-1.0, 25.0, 7.0):
        ctrl.output(t, y, z)
        ctrl.jacobian(t, y, z)
    assert len(MK.mu_tip_output.signatures) == n_out
    assert len(MK.mu_tip_jacobian.signatures) == n_jac


def test_wrong_measurement_size_is_an_input_error(arm, design):
    ctrl = _controller("pd", arm, design)
    y = Measurement(np.zeros(6), np.zeros(6), np.zeros(5), np.zeros(6))
    with pytest.raises(flexpin.InputError, match="rho"):
        ctrl.output(1.0, y, np.zeros(0))


def test_import_flexpin_does_not_load_the_kernels():
    code = "import sys, flexpin; print('flexpin._kernels.mu_tip' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


# ---------------------------------------------------------------- the kernels' pieces
def test_wrap_angle_is_numpys_remainder_bit_for_bit():
    x = np.array(
        [
            0.0,
            -0.0,
            math.pi,
            -math.pi,
            2 * math.pi,
            -2 * math.pi,
            3 * math.pi,
            -3 * math.pi,
            1e-300,
            -1e-17,
            7.5,
            -7.5,
            1e6 + 0.1,
            -1e6 - 0.1,
            math.nextafter(math.pi, 4.0),
        ]
    )
    x = np.concatenate([x, np.random.default_rng(16).uniform(-50, 50, 200)])
    e = np.zeros((x.size, 6))
    e[:, 3] = x
    want = np.array([R._wrap_angles(r)[3] for r in e])
    got = np.array([TA._wrap_angle(v) for v in x])
    np.testing.assert_array_equal(got, want)


def test_P_t_kernels_match_kinematics():
    rng = np.random.default_rng(17)
    for _ in range(20):
        rho = rng.uniform(-1.5, 1.5, 6)
        rho_dot, x = rng.normal(size=(2, 6))
        np.testing.assert_allclose(TA.P_t(rho), K.P_t_fast(rho), rtol=0, atol=1e-15)
        np.testing.assert_allclose(TA.P_t_inv(rho), K.P_t_inv_fast(rho), rtol=1e-14, atol=1e-15)
        np.testing.assert_allclose(TA.P_t_dot(rho, rho_dot), K.P_t_dot_fast(rho, rho_dot), rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(TA.dPx_drho(rho, x), R._dPx_drho(rho, x), rtol=1e-14, atol=1e-14)
        P, Pd = MK.desired_P(rho, rho_dot)
        np.testing.assert_allclose(P, K.P_t_fast(rho), rtol=0, atol=1e-15)
        np.testing.assert_allclose(Pd, K.P_t_dot_fast(rho, rho_dot), rtol=1e-14, atol=1e-14)


def test_rho_of_placement_matches_the_controller(arm):
    rng = np.random.default_rng(18)
    kin = arm.rigid
    for _ in range(10):
        th = rng.uniform(-1.0, 1.0, 6)
        M = kin.placement(th)
        np.testing.assert_array_equal(TA.rho_of_placement(M.translation, M.rotation), kin.F(th))


def test_payload_algebra_kernels_match_numpy():
    rng = np.random.default_rng(19)
    for _ in range(20):
        a = rng.normal(size=10) * 1e3
        n1, n2, n3 = rng.normal(size=(3, 6))
        np.testing.assert_allclose(TA.mass_matrix(a), mass_matrix_from_params(a), rtol=0, atol=0)
        np.testing.assert_allclose(TA.mass_times(n1), C.mass_times(n1), rtol=0, atol=0)
        np.testing.assert_allclose(TA.cross_op(n1), cross_op(n1), rtol=0, atol=0)
        np.testing.assert_allclose(TA.cross_op_right(n1), C.cross_op_right(n1), rtol=0, atol=0)
        np.testing.assert_allclose(TA.regressor(n1, n2, n3), C.regressor(n1, n2, n3), rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(TA.M_apply(a, n1), R._M_apply(a, n1), rtol=0, atol=0)
        np.testing.assert_allclose(TA.cross_apply(n1, n2), R._cross_apply(n1, n2), rtol=0, atol=0)
        np.testing.assert_allclose(TA.crossT_apply(n1, n2), R._crossT_apply(n1, n2), rtol=0, atol=0)
        np.testing.assert_allclose(TA.Yt_apply(n1, n2), R._Yt_apply(n1, n2), rtol=0, atol=0)


def test_signals_equal_the_terms_of_the_numpy_path():
    """:meth:`MuTipController.signals` (compiled, used for result files) against :meth:`terms`."""
    import flexpin
    from flexpin.control import make_controller
    from flexpin.experiment.cases import _design_gains
    from flexpin.sim.closed_loop import _ClosedLoop

    arm = flexpin.srms(payload=flexpin.Payload.paper())
    traj = flexpin.CycloidalTrajectory.paper(arm.rigid)
    g = _design_gains(None, arm.payload, traj)
    rng = np.random.default_rng(7)
    for name in ("pd", "fixed", "adaptive"):
        ctrl = make_controller(name, arm, traj, g)
        loop = _ClosedLoop(arm, ctrl)
        for t in (0.0, 7.3, 24.0):
            q = rng.normal(size=arm.nq) * 0.05
            v = rng.normal(size=arm.nq) * 0.05
            z = arm.payload.params * rng.uniform(0.5, 1.5, 10) if ctrl.adaptive else np.zeros(0)
            y = loop.measurement(q, v)
            rho_d, rho_dot_d, e, s_mu, F = ctrl.signals(t, y, z)
            tm = ctrl.terms(t, y, z)
            np.testing.assert_allclose(rho_d, tm.rho_d, rtol=0, atol=1e-14)
            np.testing.assert_allclose(rho_dot_d, tm.rho_dot_d, rtol=0, atol=1e-14)
            np.testing.assert_allclose(e, tm.rho_tilde_mu, rtol=0, atol=1e-13)
            np.testing.assert_allclose(s_mu, tm.s_mu, rtol=0, atol=1e-13)
            np.testing.assert_allclose(F, arm.rigid.F(q[:6]), rtol=0, atol=1e-13)


def test_feedforward_and_feedback_equal_the_terms(arm, design):
    rng = np.random.default_rng(17)
    for name in ("pd", "fixed", "adaptive"):
        ctrl = _controller(name, arm, design)
        q, v = random_state(arm, rng, theta_scale=0.5)
        y = _ClosedLoop(arm, ctrl).measurement(q, v)
        z = _z(name, arm, rng)
        w, Ks = ctrl.feedforward_and_feedback(9.0, y, z)
        tm = ctrl.terms(9.0, y, z)
        np.testing.assert_allclose(w, tm.W @ tm.a_hat, rtol=1e-11, atol=1e-9 * max(1.0, np.abs(w).max()))
        np.testing.assert_allclose(Ks, design[1].K_d @ tm.s_mu, rtol=1e-11, atol=1e-9 * np.abs(Ks).max())
