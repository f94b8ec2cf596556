"""A law written in Python runs on the compiled plant (:mod:`flexpin.sim.python_law`): the same
steps and results as the Python evaluation path, its own Jacobian used when it gives one, its
divergence check asked after every step, its errors handled as the Python path handles them."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

import flexpin
from flexpin.control.base import Controller, TorqueFunction

A_OPEN = np.array([800.0, 1200.0, -900.0, 300.0, -250.0, 150.0])  # N m, the open-loop amplitudes


def open_loop(t, q, v):
    return A_OPEN * np.sin(2 * np.pi * t / 20.0)


class PythonJointPD(Controller):
    """A joint PD about a fixed set point, written as a user would (no packed form)."""

    name = "python_joint_pd"

    def __init__(self, theta_ref, kp, kd, analytic=False):
        self.theta_ref, self.kp, self.kd, self.analytic = np.asarray(theta_ref, dtype=float), kp, kd, analytic

    def output(self, t, y, z):
        return self.kp * (self.theta_ref - y.theta) - self.kd * y.theta_dot, np.zeros(0)

    def jacobian(self, t, y, z):
        if not self.analytic:
            return super().jacobian(t, y, z)
        n = y.theta.size
        dtau_dy = np.zeros((n, 2 * n + 12))
        dtau_dy[:, :n] = -self.kp * np.eye(n)
        dtau_dy[:, n : 2 * n] = -self.kd * np.eye(n)
        return dtau_dy, np.zeros((n, 0)), np.zeros((0, 2 * n + 12)), np.zeros((0, 0))


def test_torque_function_runs_compiled_and_agrees_with_the_python_path(arm):
    fast = flexpin.simulate(arm, open_loop, 1.0)
    slow = flexpin.simulate(arm, open_loop, 1.0, compiled=False)
    assert fast.stats["compiled"] and not slow.stats["compiled"]
    assert fast.status == slow.status == "ok"
    # the same method on the same equations (plant kernels, Pinocchio's derivative pass, forward
    # differences of the law in Python); the two paths round differently (the error norm's sum,
    # the Jacobian's assembly), so their step sequences part at the tolerance's level: agreement
    # within the local tolerance, rtol = 1e-6 × 1 m (an elastic rate's tolerance is ω_i × 1e-6 m,
    # so its coordinate may differ by ~1e-6 m between two equally valid integrations)
    assert abs(fast.stats["n_steps"] - slow.stats["n_steps"]) <= 0.05 * slow.stats["n_steps"]
    assert_allclose(fast.q, slow.q, rtol=0, atol=1e-6)
    assert_allclose(fast.tau, open_loop(fast.t[:, None], None, None), rtol=1e-14, atol=1e-10)
    assert_allclose(fast.tip_pose, slow.tip_pose, rtol=0, atol=1e-6)


def test_controller_subclass_runs_compiled_and_agrees_with_the_python_path(arm):
    theta_ref = np.full(6, 0.01)
    ctrl = PythonJointPD(theta_ref, 2e5, 2e6)
    fast = flexpin.simulate(arm, ctrl, 1.0)
    slow = flexpin.simulate(arm, ctrl, 1.0, compiled=False)
    assert fast.stats["compiled"] and fast.status == slow.status == "ok"
    assert abs(fast.stats["n_steps"] - slow.stats["n_steps"]) <= 0.05 * slow.stats["n_steps"]
    assert_allclose(fast.q, slow.q, rtol=0, atol=1e-7)
    assert_allclose(fast.tau, slow.tau, rtol=1e-6, atol=1e-2)  # (N m, of torques ~1e3 N m)
    # the joints move towards the set point: the law really acts
    assert np.all(np.sign(fast.q[-1, :6]) == 1.0)


def test_a_law_that_gives_its_jacobian_is_not_differentiated(arm):
    calls = {"jacobian": 0, "fn": 0}

    def fn(t, q, v):
        calls["fn"] += 1
        return open_loop(t, q, v)

    def jac(t, q, v):
        calls["jacobian"] += 1
        return np.zeros((6, arm.nq)), np.zeros((6, arm.nq))

    res = flexpin.simulate(arm, TorqueFunction(fn, jacobian=jac), 1.0)
    ref = flexpin.simulate(arm, open_loop, 1.0)
    assert res.status == "ok"
    assert calls["jacobian"] == res.stats["njev"]  # once per step
    # per step: the stages, the end point and ∂τ/∂t only — no 2 nq forward differences
    assert calls["fn"] < res.stats["njev"] * 10 + len(res.t)
    # an open-loop input's Jacobian is exactly zero: the same run as by differences
    assert_allclose(res.q, ref.q, rtol=0, atol=1e-12)


def test_analytic_and_difference_jacobians_give_the_same_run(arm):
    theta_ref = np.full(6, 0.01)
    a = flexpin.simulate(arm, PythonJointPD(theta_ref, 2e5, 2e6, analytic=True), 1.0)
    b = flexpin.simulate(arm, PythonJointPD(theta_ref, 2e5, 2e6, analytic=False), 1.0)
    assert a.status == b.status == "ok"
    assert_allclose(a.q, b.q, rtol=0, atol=1e-8)  # (the Jacobian only enters the Rosenbrock matrix)


class _Bounded(PythonJointPD):
    def diverged(self, t, y, z):
        return "joint 6 passed 2e-4 rad" if y.theta[5] > 2e-4 else None


@pytest.mark.parametrize("compiled", [True, False])
def test_a_controllers_own_divergence_check_stops_the_run(arm, compiled):
    res = flexpin.simulate(arm, _Bounded(np.full(6, 0.01), 2e5, 2e6), 2.0, compiled=compiled)
    assert res.status == "diverged"
    assert "joint 6 passed 2e-4 rad" in res.message
    assert res.q[-1, 5] <= 2e-4  # the diverged step contributes no samples
    assert 0.0 < res.t_end < 2.0


@pytest.mark.parametrize("compiled", [True, False])
def test_errors_of_a_python_law(arm, compiled):
    def bug(t, q, v):
        if t > 0.05:
            raise TypeError("my bug")
        return np.zeros(6)

    with pytest.raises(TypeError, match="my bug"):
        flexpin.simulate(arm, bug, 0.2, compiled=compiled)

    def refuses(t, q, v):
        if t > 0.05:
            raise flexpin.SimulationDiverged("the law gave up", t)
        return np.zeros(6)

    res = flexpin.simulate(arm, refuses, 0.2, compiled=compiled)
    assert res.status == "failed" and "the law gave up" in res.message
    assert 0.0 < res.t_end <= 0.05 + 1e-12
    assert np.all(np.isfinite(res.q))

    with pytest.raises(flexpin.InputError, match=r"shape \(3,\).*expected \(6,\)"):
        flexpin.simulate(arm, lambda t, q, v: np.zeros(3), 0.1, compiled=compiled)


class _MovingSetPoint(PythonJointPD):
    """A joint PD about θ_ref(t) = θ_ref sin(t); its Jacobian may give ∂τ/∂t = k_p θ_ref cos(t)."""

    def __init__(self, *args, with_time=False, **kw):
        super().__init__(*args, analytic=True, **kw)
        self.with_time, self.calls = with_time, 0

    def output(self, t, y, z):
        self.calls += 1
        return self.kp * (self.theta_ref * np.sin(t) - y.theta) - self.kd * y.theta_dot, np.zeros(0)

    def jacobian(self, t, y, z):
        J = super().jacobian(t, y, z)
        return (*J, self.kp * self.theta_ref * np.cos(t), np.zeros(0)) if self.with_time else J


@pytest.mark.parametrize("compiled", [True, False])
def test_a_jacobian_that_gives_the_time_derivative_saves_the_difference_in_t(arm, compiled):
    theta_ref = np.full(6, 0.01)
    a = _MovingSetPoint(theta_ref, 2e5, 2e6, with_time=True)
    b = _MovingSetPoint(theta_ref, 2e5, 2e6, with_time=False)
    ra = flexpin.simulate(arm, a, 1.0, compiled=compiled)
    rb = flexpin.simulate(arm, b, 1.0, compiled=compiled)
    assert ra.status == rb.status == "ok"
    # the exact ∂τ/∂t against its forward difference (relative error ~1e-7) in the Rosenbrock
    # matrix only: the same run to well within the local tolerance
    assert ra.stats["n_steps"] == rb.stats["n_steps"]
    assert_allclose(ra.q, rb.q, rtol=0, atol=1e-9)
    # one call of output fewer per step: the forward difference in t
    assert b.calls - a.calls == rb.stats["njev"]


@pytest.mark.parametrize("compiled", [True, False])
def test_a_torque_jacobian_may_give_the_time_derivative(arm, compiled):
    calls = {"fn": 0}
    w = 2 * np.pi / 20.0

    def fn(t, q, v):
        calls["fn"] += 1
        return open_loop(t, q, v)

    zero = np.zeros((6, arm.nq))
    with_t = TorqueFunction(fn, jacobian=lambda t, q, v: (zero, zero, A_OPEN * w * np.cos(w * t)))
    without = TorqueFunction(fn, jacobian=lambda t, q, v: (zero, zero))
    ra = flexpin.simulate(arm, with_t, 0.5, compiled=compiled)
    n_with = calls["fn"]
    calls["fn"] = 0
    rb = flexpin.simulate(arm, without, 0.5, compiled=compiled)
    assert ra.status == rb.status == "ok"
    # besides its f-evaluations, the law is called once more per step without ∂τ/∂t, not with it
    # (the output sampling calls it the same number of times in both runs)
    assert n_with - ra.stats["nfev"] == calls["fn"] - rb.stats["nfev"] - rb.stats["njev"]
    # (this undamped open-loop run's step sequence parts at the tolerance's level: 291 and 288
    # steps here, so the agreement is the local tolerance's, as between the two paths above)
    assert_allclose(ra.q, rb.q, rtol=0, atol=1e-6)


@pytest.mark.parametrize("compiled", [True, False])
def test_a_jacobian_of_the_wrong_length_is_named(arm, compiled):
    class Five(PythonJointPD):
        def jacobian(self, t, y, z):
            return (*super().jacobian(t, y, z), np.zeros(6))

    with pytest.raises(flexpin.InputError, match=r"Five.jacobian returned 5 items; expected 4"):
        flexpin.simulate(arm, Five(np.zeros(6), 2e5, 2e6, analytic=True), 0.1, compiled=compiled)
    bad = TorqueFunction(open_loop, jacobian=lambda t, q, v: (np.zeros((6, arm.nq)),))
    with pytest.raises(flexpin.InputError, match=r"returned 1 items; expected 2"):
        flexpin.simulate(arm, bad, 0.1, compiled=compiled)


@pytest.mark.parametrize("compiled", [True, False])
def test_a_jacobian_of_the_wrong_shape_is_named(arm, compiled):
    class Narrow(PythonJointPD):
        def jacobian(self, t, y, z):
            J = super().jacobian(t, y, z)
            return (J[0][:, :5], *J[1:])

    with pytest.raises(
        flexpin.InputError, match=r"controller Narrow returned dtau/dy of shape \(6, 5\).*expected \(6, 24\)"
    ):
        flexpin.simulate(arm, Narrow(np.zeros(6), 2e5, 2e6, analytic=True), 0.1, compiled=compiled)
    zero = np.zeros((6, arm.nq))
    bad_t = TorqueFunction(open_loop, jacobian=lambda t, q, v: (zero, zero, np.zeros(2)))
    with pytest.raises(flexpin.InputError, match=r"torque function returned a time derivative dtau/dt of shape \(2,\)"):
        flexpin.simulate(arm, bad_t, 0.1, compiled=compiled)


class _FailsAtOneSample(Controller):
    """The joint PD, raising ``exc`` at exactly t = 0.5 s: an output sample's time, which no
    integrator stage of this run reaches, so only the output sampling sees the error."""

    name = "fails_at_one_sample"

    def __init__(self, exc):
        self.pd, self.exc, self.calls = PythonJointPD(np.full(6, 0.01), 2e5, 2e6), exc, 0

    def output(self, t, y, z):
        self.calls += 1
        if t == 0.5:
            raise self.exc
        return self.pd.output(t, y, z)


def test_the_output_samples_of_a_python_law_are_its_own_outputs(arm):
    # the compiled sampling (tip states in one kernel call, the law called back per sample) gives
    # exactly what the law returns at the sampled state and tip state
    ctrl = PythonJointPD(np.full(6, 0.01), 2e5, 2e6)
    res = flexpin.simulate(arm, ctrl, 1.0)
    nj = arm.n_joints
    for i in range(0, len(res.t), 7):
        q, v = res.q[i], res.v[i]
        rho, rho_dot = arm._tip_state(q, v)
        y = flexpin.Measurement(q[:nj].copy(), v[:nj].copy(), rho, rho_dot)
        np.testing.assert_array_equal(res.tau[i], ctrl.output(res.t[i], y, res.z[i])[0])
        np.testing.assert_array_equal(res.tip_pose[i, :6], rho)
    torque = flexpin.simulate(arm, open_loop, 1.0)
    np.testing.assert_array_equal(torque.tau, np.array([open_loop(t, None, None) for t in torque.t]))


def test_a_flexpin_error_at_an_output_sample_gives_a_nan_torque_there_only(arm):
    ctrl = _FailsAtOneSample(flexpin.SingularityError("undefined here"))
    res = flexpin.simulate(arm, ctrl, 1.0)
    assert res.status == "ok"
    bad = np.flatnonzero(~np.isfinite(res.tau).all(axis=1))
    assert res.t[bad].tolist() == [0.5]
    ref = flexpin.simulate(arm, ctrl.pd, 1.0)  # the same law without the error: every other sample
    keep = res.t != 0.5
    np.testing.assert_array_equal(res.tau[keep], ref.tau[keep])
    np.testing.assert_array_equal(res.q, ref.q)


def test_a_users_bug_at_an_output_sample_propagates_unchanged(arm):
    ctrl = _FailsAtOneSample(TypeError("a bug in the law"))
    with pytest.raises(TypeError, match="a bug in the law"):
        flexpin.simulate(arm, ctrl, 1.0)
