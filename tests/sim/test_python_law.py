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
