"""Every run ends, in bounded time, with a Result that says why: a collapsed or stalled step size,
the 3-2-1 Euler singularity and a flexpin error in the law end it as "failed"; the output samples
never stop a run (NaN angles where they are undefined, the orientation kept as a quaternion); a
user's own bug propagates unchanged."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from numpy.testing import assert_allclose

import flexpin
from flexpin._kernels.layouts import STALL_STEPS
from flexpin.model.kinematics import quaternion_321, rotation_321


@pytest.fixture(scope="module")
def rigid():
    return flexpin.srms(flexible=False, payload=flexpin.Payload.paper())


def test_quaternion_of_the_321_angles_is_the_rotation(rng):
    psi = rng.uniform([-np.pi, -1.5, -np.pi], [np.pi, 1.5, np.pi], size=(50, 3))
    q = quaternion_321(psi)
    assert_allclose(np.linalg.norm(q, axis=1), 1.0, rtol=0, atol=1e-15)
    assert np.all(q[:, 3] >= 0)
    for p, qi in zip(psi, q):
        R = pin.Quaternion(qi[3], qi[0], qi[1], qi[2]).toRotationMatrix()  # (w, x, y, z) constructor
        assert_allclose(R, rotation_321(p), rtol=0, atol=1e-14)


def test_a_torque_function_at_the_euler_singularity_gives_a_failed_result(rigid):
    """The issue's case: a plain torque function that refuses the tip near the Euler singularity
    (as arm.tip_pose does at it), the rigid SRMS thrown through θ1 = π/2 at 0.5 rad/s."""

    def torque(t, q, v):
        R = rigid.tip_placement(q).rotation
        if np.hypot(R[0, 0], R[1, 0]) < 1e-2:  # |ψ2| within 0.01 rad of π/2
            raise flexpin.SingularityError("my law needs the 3-2-1 angles: the tip is near the Euler singularity")
        return np.zeros(6)

    q0, v0 = np.zeros(rigid.nq), np.zeros(rigid.nq)
    q0[0], v0[0] = np.pi / 2 - 0.02, 0.5
    r = flexpin.simulate(rigid, torque, 0.2, q0=q0, v0=v0)
    assert r.stats["n_steps"] < 2 * STALL_STEPS
    assert r.status == "failed" and "Euler singularity" in r.message, r.message
    # it stops no later than the state's own entry into the band, at (0.02 - 0.01) / 0.5 = 0.02 s
    # (a Rosenbrock stage, evaluated ahead of the state, may enter it first)
    assert 0.0 < r.t_end < 0.02 + 1e-9
    # the samples up to the stop are all there and finite (the angles are defined before it)
    assert np.all(np.isfinite(r.tip_pose)) and np.all(np.isfinite(r.tip_quaternion))


def test_samples_at_the_singularity_have_nan_angles_and_a_quaternion(rigid):
    """A free (τ = 0, not reading ρ) motion through the singularity runs to its end; the samples
    there carry NaN angles and a finite orientation that matches the kinematics."""
    q0, v0 = np.zeros(rigid.nq), np.zeros(rigid.nq)
    q0[0] = np.pi / 2 - 0.05
    v0[0] = 0.05 / 0.5  # through π/2 at exactly t = 0.5 s, a sample time
    r = flexpin.simulate(rigid, lambda t, q, v: np.zeros(6), 1.0, q0=q0, v0=v0, dt_out=0.01)
    assert r.status == "ok", r.message
    i = int(np.argmin(np.abs(r.t - 0.5)))
    R = rigid.tip_placement(r.q[i]).rotation
    if np.hypot(R[0, 0], R[1, 0]) < 1e-6:  # (the sample is at the singularity itself)
        assert np.all(np.isnan(r.tip_pose[i, 3:])) and np.all(np.isfinite(r.tip_pose[i, :3]))
    for j in (0, i, len(r.t) - 1):
        qj = r.tip_quaternion[j]
        assert_allclose(
            pin.Quaternion(qj[3], qj[0], qj[1], qj[2]).toRotationMatrix(),
            rigid.tip_placement(r.q[j]).rotation,
            rtol=0,
            atol=1e-9,
        )


def test_a_stalled_run_ends_in_bounded_time():
    """A torque oscillating at 10⁹ rad/s with 10⁹ N m keeps the step size near 10⁻⁹ s, far below
    any useful value but far above underflow: the run stops after STALL_STEPS steps that advance
    less than 1e-5 of it, as "failed", instead of crawling through 10⁸ steps."""
    arm = flexpin.srms(flexible=False)

    def buzz(t, q, v):
        tau = np.zeros(6)
        tau[5] = 1e9 * np.sin(1e9 * t)
        return tau

    r = flexpin.simulate(arm, buzz, 0.1)
    assert r.status == "failed" and "stalled" in r.message, r.message
    assert r.stats["n_steps"] < 20 * STALL_STEPS
    assert r.t_end < 5.0


def test_a_users_own_bug_propagates_unchanged(rigid):
    def torque(t, q, v):
        if t > 0.01:
            raise TypeError("my bug")
        return np.zeros(6)

    with pytest.raises(TypeError, match="my bug"):
        flexpin.simulate(rigid, torque, 0.1)


def test_a_flexpin_error_in_a_controller_gives_a_failed_result(rigid):
    class Law(flexpin.Controller):
        def output(self, t, y, z):
            if t > 0.01:
                raise flexpin.SimulationDiverged("my law gave up", t)
            return np.zeros(6), np.zeros(0)

        def jacobian(self, t, y, z):
            return np.zeros((6, 24)), np.zeros((6, 0)), np.zeros((0, 24)), np.zeros((0, 0))

    r = flexpin.simulate(rigid, Law(), 0.1)
    assert r.status == "failed" and "my law gave up" in r.message
    assert r.t_end <= 0.01 + 1e-12


def test_results_without_a_quaternion_still_load(tmp_path, rigid):
    """Files written before tip_quaternion existed load with it None."""
    r = flexpin.simulate(rigid, lambda t, q, v: np.zeros(6), 0.05)
    assert r.tip_quaternion is not None and r.tip_quaternion.shape == (len(r.t), 4)
    r.tip_quaternion = None
    back = flexpin.load_result(r.save(tmp_path / "old.npz"))
    assert back.tip_quaternion is None
    assert_allclose(back.tip_pose, r.tip_pose, rtol=0, atol=0)
