"""simulate's arguments and a law's outputs, checked before and while a run uses them: bad input is
an InputError naming the field; a law's flexpin error (at t = 0 too, or in ``diverged``) and a
non-finite output end the run as a failed Result on both paths; the law gets arrays of its own; the
last sample is at t_final."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import numpy as np
import pytest
from numpy.testing import assert_allclose

import flexpin
from flexpin.errors import FlexpinError, InputError
from flexpin.sim.python_law import _forward_differences
from flexpin.sim.run_inputs import MAX_OUTPUT_SAMPLES, output_times

PATHS = pytest.mark.parametrize("compiled", [True, False], ids=["compiled", "python"])


@pytest.fixture(scope="module")
def srms():
    return flexpin.srms(payload=flexpin.Payload.paper())


def _zero(t, q, v):
    return np.zeros(6)


class _Still(flexpin.Controller):
    def output(self, t, y, z):
        return np.zeros(y.theta.size), np.zeros(0)


# ---------------------------------------------------------------- arguments
@pytest.mark.parametrize(
    "kw, field",
    [
        (dict(rtol=0.0), "rtol"),
        (dict(rtol=-1e-6), "rtol"),
        (dict(rtol=10.0), "rtol"),
        (dict(rtol=np.nan), "rtol"),
        (dict(rtol="1e-6"), "rtol"),
        (dict(atol=-1.0), "atol"),
        (dict(atol=0.0), "atol"),
        (dict(atol=np.nan), "atol"),
        (dict(atol=np.ones(5)), "atol"),
        (dict(atol="energies"), "atol"),
        (dict(max_step=0.0), "max_step"),
        (dict(max_step=-1.0), "max_step"),
        (dict(max_step=np.nan), "max_step"),
        (dict(elastic_bound=-1.0), "elastic_bound"),
        (dict(elastic_bound=np.nan), "elastic_bound"),
        (dict(progress=5), "progress"),
        (dict(meta=[1, 2]), "meta"),
        (dict(dt_out=1e-9), "dt_out"),
    ],
)
def test_bad_arguments_are_input_errors_naming_the_field(srms, kw, field):
    with pytest.raises(InputError, match=rf"^{field}:"):
        flexpin.simulate(srms, _zero, 0.1, **kw)


def test_bad_arguments_of_a_prescribed_run_are_input_errors(srms):
    path = lambda t: (np.zeros(6), np.zeros(6), np.zeros(6))  # noqa: E731
    for kw, field in (
        (dict(rtol=0.0), "rtol"),
        (dict(max_step=-1.0), "max_step"),
        (dict(elastic_bound=0.0), "elastic_bound"),
    ):
        with pytest.raises(InputError, match=rf"^{field}:"):
            flexpin.simulate(srms, None, 0.1, prescribed=path, **kw)


def test_too_many_output_samples_is_an_input_error(srms):
    with pytest.raises(InputError, match=r"^dt_out: .*output samples"):
        flexpin.simulate(srms, _zero, 1e8)  # 1e10 samples at the default dt_out
    assert len(output_times(MAX_OUTPUT_SAMPLES - 1.0, 1.0)) == MAX_OUTPUT_SAMPLES


def test_arm_and_torque_of_the_wrong_type_are_input_errors(srms):
    with pytest.raises(InputError, match=r"^arm: expected a flexpin.FlexibleArm"):
        flexpin.simulate("srms", _zero, 0.1)
    with pytest.raises(InputError, match=r"^torque: TorqueFunction needs a callable"):
        flexpin.TorqueFunction(5)
    with pytest.raises(InputError, match=r"^torque: the jacobian of a TorqueFunction"):
        flexpin.TorqueFunction(_zero, jacobian=3)


@pytest.mark.parametrize("z0, what", [(np.zeros(3), r"returned shape \(3,\)"), (np.array([0.0, np.nan]), "NaN")])
def test_an_initial_state_that_does_not_match_n_states_is_an_input_error(z0, what):
    class Wrong(flexpin.Controller):
        n_states = 2

        def initial_state(self):
            return z0

        def output(self, t, y, z):
            return np.zeros(y.theta.size), np.zeros(2)

    arm = flexpin.planar_two_link(payload=flexpin.Payload.paper())
    for compiled in (True, False):
        with pytest.raises(InputError, match=rf"controller Wrong: initial_state\(\) .*{what}"):
            flexpin.simulate(arm, Wrong(), 0.1, compiled=compiled)


def test_a_wrong_initial_state_leaves_the_process_intact():
    """It reached the compiled kernels once and corrupted the heap (the process aborted at exit)."""
    code = textwrap.dedent(
        """
        import numpy as np, flexpin
        class C(flexpin.Controller):
            n_states = 2
            def initial_state(self): return np.zeros(3)
            def output(self, t, y, z): return np.zeros(y.theta.size), np.zeros(3)
        try:
            flexpin.simulate(flexpin.planar_two_link(payload=flexpin.Payload.paper()), C(), 0.2)
        except flexpin.InputError as exc:
            print("InputError:", exc)
        """
    )
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    assert "InputError: controller C: initial_state()" in p.stdout
    assert "corrupted" not in p.stderr and "free()" not in p.stderr


# ---------------------------------------------------------------- law outputs
@PATHS
def test_a_law_that_returns_no_pair_or_wrong_shapes_is_an_input_error(srms, compiled):
    class TauOnly(flexpin.Controller):
        def output(self, t, y, z):
            return np.zeros(6)

    class WrongRate(flexpin.Controller):
        n_states = 2

        def output(self, t, y, z):
            return np.zeros(6), np.zeros(3)

    class NoJacobian(_Still):
        def jacobian(self, t, y, z):
            return None

    cases = [
        (TauOnly(), r"TauOnly.output returned ndarray .* expected the pair"),
        (WrongRate(), r"WrongRate returned a state rate of shape \(3,\) .* expected \(2,\)"),
        (NoJacobian(), r"NoJacobian.jacobian returned 1 items"),
        (lambda t, q, v: {"a": 1}, r"not an array of numbers"),
        (lambda t, q, v: np.zeros(6) + 1j, r"complex numbers"),
    ]
    for law, msg in cases:
        with pytest.raises(InputError, match=msg):
            flexpin.simulate(srms, law, 0.1, compiled=compiled)


@PATHS
def test_a_flexpin_error_at_the_start_or_in_diverged_gives_a_failed_result(srms, compiled):
    def at_start(t, q, v):
        raise FlexpinError("my law refuses this state")

    class RefusesToJudge(_Still):
        def diverged(self, t, y, z):
            raise FlexpinError("my divergence check refuses this state")

    r = flexpin.simulate(srms, at_start, 0.1, compiled=compiled)
    assert (r.status, r.t_end, len(r.t)) == ("failed", 0.0, 1)
    assert "my law refuses this state" in r.message
    r = flexpin.simulate(srms, RefusesToJudge(), 0.1, compiled=compiled)
    assert r.status == "failed" and "my divergence check refuses" in r.message
    assert r.t_end <= 1e-3


@PATHS
def test_a_start_at_the_euler_singularity(srms, compiled):
    """The tip pitch at π/2: a torque function does not read the angles (the run ends ok, NaN angles,
    a finite quaternion); a controller measures them (a failed run saying why)."""
    q0 = np.zeros(srms.nq)
    q0[0] = np.pi / 2
    r = flexpin.simulate(srms, _zero, 0.1, q0=q0, compiled=compiled)
    assert r.status == "ok" and r.t[-1] == 0.1
    assert np.isnan(r.tip_pose[0, 3:]).any() and np.all(np.isfinite(r.tip_quaternion))
    assert_allclose(r.q, np.tile(q0, (len(r.t), 1)), rtol=0, atol=1e-15)  # at rest, no torque
    r = flexpin.simulate(srms, _Still(), 0.1, q0=q0, compiled=compiled)
    assert r.status == "failed" and r.t_end == 0.0 and "Euler singularity" in r.message


@PATHS
def test_a_non_finite_torque_ends_the_run_where_it_appears_and_is_named(srms, compiled):
    def torque(t, q, v):
        return np.full(6, np.nan) if t > 0.1 else np.zeros(6)

    r = flexpin.simulate(srms, torque, 0.3, compiled=compiled)
    assert r.status == "failed"
    assert "the torque function returned a torque that is not finite at t = 0.1" in r.message, r.message
    assert "underflow" not in r.message  # (the step that reaches 0.1 stops at its ∂τ/∂t point)
    assert 0.1 - 1e-6 < r.t_end <= 0.1  # the stages beyond it were rejected, the steps before kept
    assert_allclose(r.t, np.arange(10) * 0.01, rtol=0, atol=1e-15)
    other = flexpin.simulate(srms, torque, 0.3, compiled=not compiled)
    assert (other.message, other.stats["n_steps"]) == (r.message, r.stats["n_steps"])


@PATHS
def test_a_rejected_non_finite_stage_is_not_blamed_for_a_later_failure(srms, compiled):
    hit = []

    def torque(t, q, v):
        if t > 0.2:
            raise FlexpinError("my law: the commanded torque exceeds the actuator rating")
        if 0.05 < t < 0.06 and not hit:  # one stage, once: its step is rejected and retried
            hit.append(t)
            return np.full(6, np.nan)
        return 100.0 * np.ones(6)

    r = flexpin.simulate(srms, torque, 0.3, compiled=compiled)
    assert hit and r.status == "failed"
    assert r.message.endswith("my law: the commanded torque exceeds the actuator rating"), r.message


@PATHS
def test_a_non_finite_controller_jacobian_ends_the_run_naming_where(srms, compiled):
    class BadJacobian(_Still):
        def jacobian(self, t, y, z):
            J = super().jacobian(t, y, z)
            J[0][2, 5] = np.nan
            return J

    r = flexpin.simulate(srms, BadJacobian(), 0.1, compiled=compiled)
    assert r.status == "failed" and r.t_end == 0.0
    assert (
        "returned dtau/dy that is not finite at t = 0 s: 1 of its 144 entries (the first at index (2, 5)" in r.message
    )


@pytest.mark.parametrize("how", ["nan", "raises"])
@PATHS
def test_a_digital_law_that_fails_at_its_first_sample(srms, compiled, how):
    class FirstSample(_Still):
        def output(self, t, y, z):
            if how == "raises":
                raise FlexpinError("my law cannot start here")
            return np.full(6, np.nan), np.zeros(0)

    r = flexpin.simulate(srms, FirstSample(), 0.1, control_rate=100.0, compiled=compiled)
    assert r.status == "failed" and r.t_end == 0.0 and len(r.t) == 1
    assert ("my law cannot start here" if how == "raises" else "a torque that is not finite at t = 0 s") in r.message
    assert np.isnan(r.tau).all()


# ---------------------------------------------------------------- the law's own arrays
@PATHS
def test_a_law_that_changes_its_arguments_changes_nothing_else(srms, compiled):
    def pure(t, q, v):
        return -1e4 * (q[:6] - 0.1) - 1e4 * v[:6]

    def in_place(t, q, v):  # the same law, computing its error in its arguments
        q[:6] -= 0.1
        v *= 1e4
        return -1e4 * q[:6] - v[:6]

    a = flexpin.simulate(srms, pure, 0.3, compiled=compiled)
    b = flexpin.simulate(srms, in_place, 0.3, compiled=compiled)
    assert a.status == b.status == "ok"
    assert_allclose(b.q, a.q, rtol=0, atol=1e-12)
    assert_allclose(b.tau, a.tau, rtol=0, atol=1e-6)


def test_forward_differences_give_every_call_its_own_arrays():
    def pure(t, q, v):
        return np.array([q @ q + 3.0 * v[0], np.sin(v[1]) * q[0]])

    def in_place(t, q, v):
        out = pure(t, q, v)
        q[:] = 7.0
        v[:] = -7.0
        return out

    q, v = np.array([0.3, -0.2]), np.array([0.5, 1.0])
    want = _forward_differences(pure, 0.0, q, v, pure(0.0, q, v))
    got = _forward_differences(in_place, 0.0, q.copy(), v.copy(), pure(0.0, q, v))
    assert_allclose(got[0], want[0], rtol=0, atol=0)
    assert_allclose(got[1], want[1], rtol=0, atol=0)
    assert_allclose(want[0], [[0.6, -0.4], [np.sin(1.0), 0.0]], rtol=0, atol=1e-6)  # (the exact derivatives)


class _Copying(flexpin.Controller):
    def output(self, t, y, z):
        return -2e4 * y.theta - 4e4 * y.theta_dot + 100.0 * np.sin(t), np.zeros(0)


class _Buffered(_Copying):
    """The same law, refilling and returning one array of its own."""

    def __init__(self):
        self.b = np.zeros(6)

    def output(self, t, y, z):
        self.b[:] = super().output(t, y, z)[0]
        return self.b, np.zeros(0)


def test_the_default_jacobian_of_a_law_that_returns_its_buffer():
    """The default forward differences used to see every perturbed output in their base point (a
    zero Jacobian: 15x the steps)."""
    rng = np.random.default_rng(3)
    y = flexpin.Measurement(rng.normal(size=6), rng.normal(size=6), rng.normal(size=6), rng.normal(size=6))
    for a, b in zip(_Copying().jacobian(0.3, y, np.zeros(0)), _Buffered().jacobian(0.3, y, np.zeros(0))):
        assert_allclose(b, a, rtol=0, atol=0)
    assert_allclose(_Copying().jacobian(0.3, y, np.zeros(0))[0][:, :6], -2e4 * np.eye(6), rtol=1e-6)


@PATHS
def test_a_law_that_returns_its_buffer_runs_as_one_that_does_not(srms, compiled):
    """On the Python path the cached torque, ∂τ/∂t's base point and every output sample were the
    law's one buffer (the Result's τ one row 31 times, 58 steps against 9)."""
    a = flexpin.simulate(srms, _Copying(), 0.3, compiled=compiled)
    b = flexpin.simulate(srms, _Buffered(), 0.3, compiled=compiled)
    assert a.stats["n_steps"] == b.stats["n_steps"]
    assert_allclose(b.q, a.q, rtol=0, atol=1e-14)
    assert_allclose(b.tau, a.tau, rtol=0, atol=1e-9)
    assert len(np.unique(b.tau[:, 0])) == len(b.t)  # (a torque that changes, sample by sample)


@PATHS
def test_a_controller_that_changes_its_arguments_changes_nothing_else(srms, compiled):
    """Changing y and z in place, in output (also at the default Jacobian's points) and in diverged."""

    class Pure(flexpin.Controller):
        n_states = 1

        def output(self, t, y, z):
            return -2e4 * (y.theta - 0.01 * z[0]) - 4e4 * y.theta_dot, np.array([1.0 - z[0]])

        def diverged(self, t, y, z):
            return None

    class InPlace(Pure):
        def output(self, t, y, z):
            out = super().output(t, y, z)
            y.theta[:] = 0.0
            y.rho[:] = 0.0
            z -= 5.0
            return out

        def diverged(self, t, y, z):
            y.theta_dot[:] = 1.0
            z *= 0.0
            return None

    a = flexpin.simulate(srms, Pure(), 0.3, compiled=compiled)
    b = flexpin.simulate(srms, InPlace(), 0.3, compiled=compiled)
    assert a.status == b.status == "ok"
    assert a.stats["n_steps"] == b.stats["n_steps"]
    assert_allclose(b.q, a.q, rtol=0, atol=1e-14)
    assert_allclose(b.z, a.z, rtol=0, atol=1e-14)
    assert_allclose(a.z[:, 0], 1.0 - np.exp(-a.t), rtol=0, atol=1e-6)  # (ż = 1 - z)


# ---------------------------------------------------------------- the last sample
@PATHS
def test_the_last_sample_is_at_t_final_when_dt_out_does_not_divide_it(srms, compiled):
    def torque(t, q, v):
        return 300.0 * np.sin(2 * np.pi * t / 0.5) * np.ones(6)

    r = flexpin.simulate(srms, torque, 0.25, dt_out=0.1, compiled=compiled)
    assert_allclose(r.t, [0.0, 0.1, 0.2, 0.25], rtol=0, atol=0)
    assert r.status == "ok" and r.t_end == 0.25
    fine = flexpin.simulate(srms, torque, 0.25, dt_out=0.05, compiled=compiled)
    assert_allclose(r.q[-1], fine.q[-1], rtol=0, atol=1e-12)
    assert_allclose(r.q[:3], fine.q[[0, 2, 4]], rtol=0, atol=1e-12)
    one = flexpin.simulate(srms, torque, 0.2, dt_out=1.0, compiled=compiled)
    assert_allclose(one.t, [0.0, 0.2], rtol=0, atol=0)


def test_output_times_at_rounding_and_tiny_lengths():
    assert_allclose(output_times(1e-10, 0.01), [0.0, 1e-10], rtol=0, atol=0)
    for t_final, dt_out, n in (
        (30.0, 0.01, 3001),
        (0.3, 0.1, 4),
        (1e4, 0.01, 1_000_001),
        (0.1, float(np.float32(0.01)), 11),
    ):
        t = output_times(t_final, dt_out)
        assert (len(t), t[0], t[-1]) == (n, 0.0, t_final)
        assert_allclose(np.diff(t), dt_out, rtol=1e-6)


def test_a_prescribed_run_ends_at_t_final_and_runs_through_the_euler_singularity(srms):
    theta = np.zeros(6)
    theta[0] = np.pi / 2  # the tip pitch exactly at π/2, held
    r = flexpin.simulate(srms, None, 0.25, dt_out=0.1, prescribed=lambda t: (theta, np.zeros(6), np.zeros(6)))
    assert r.status == "ok"
    assert_allclose(r.t, [0.0, 0.1, 0.2, 0.25], rtol=0, atol=0)
    assert np.isnan(r.tip_pose[:, 3:]).any(axis=1).all() and np.all(np.isfinite(r.tip_quaternion))
    assert_allclose(r.q[:, 6:], 0.0, rtol=0, atol=0)  # at rest: no elastic motion, no torque
    assert_allclose(r.tau, 0.0, rtol=0, atol=1e-9)
