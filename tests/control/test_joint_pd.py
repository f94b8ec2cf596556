"""Joint-space PD baseline: its exact Jacobian and its equivalence with the torque-callable form."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from _numeric import central_jacobian

import flexpin
from flexpin import JointPDController, Measurement
from flexpin.errors import InputError


@pytest.fixture(scope="module")
def setup():
    arm = flexpin.srms(payload=flexpin.Payload.paper())
    traj = flexpin.CycloidalTrajectory.paper(arm.rigid)
    return arm, traj


def test_output_and_jacobian(setup):
    arm, traj = setup
    Kp, Kd = np.linspace(1e5, 3e5, 6), 2e6
    c = JointPDController(traj, Kp, Kd)
    rng = np.random.default_rng(0)
    y = Measurement(*rng.normal(size=(4, 6)))
    th, thd, _ = traj.joint(7.0)
    tau, zd = c.output(7.0, y, np.zeros(0))
    assert_allclose(tau, Kp * (th - y.theta) + Kd * (thd - y.theta_dot), rtol=1e-14)
    assert zd.size == 0
    exact = c.jacobian(7.0, y, np.zeros(0))
    numeric = central_jacobian(c, 7.0, y, np.zeros(0))
    for a, b in zip(exact, numeric):
        assert a.shape == b.shape
        if b.size:
            assert_allclose(a, b, rtol=1e-7, atol=1e-6 * max(1.0, np.abs(b).max()))


def test_simulation_equals_the_torque_callable(setup):
    arm, traj = setup

    def pd(t, q, v):
        th, thd, _ = traj.joint(t)
        return 2e5 * (th - q[:6]) + 2e6 * (thd - v[:6])

    a = flexpin.simulate(arm, JointPDController(traj, 2e5, 2e6), 2.0, rtol=1e-9)
    b = flexpin.simulate(arm, pd, 2.0, rtol=1e-9)
    assert a.ok and b.ok
    assert_allclose(a.q, b.q, rtol=0, atol=1e-8)
    assert_allclose(a.tau, b.tau, rtol=1e-6, atol=1e-3)


def test_bad_gains_name_the_field(setup):
    _, traj = setup
    with pytest.raises(InputError, match="K_p"):
        JointPDController(traj, [1.0, 2.0], 1.0)
    with pytest.raises(InputError, match="K_d"):
        JointPDController(traj, 1.0, -1.0)
    with pytest.raises(InputError, match="trajectory"):
        JointPDController(object(), 1.0, 1.0)
