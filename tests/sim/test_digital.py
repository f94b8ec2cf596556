"""A law run as a digital controller: zero-order hold between samples, seeded noise per signal,
quantisation, torque limits; the compiled and Python paths agree, and a fast enough loop tends to
the continuous law at first order in the sample period."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

import flexpin
from flexpin.control import make_controller
from flexpin.control.base import Controller, Measurement
from flexpin.control.digital import DigitalLoop, SampledLaw
from flexpin.experiment.cases import _design_gains


class JointPD(Controller):
    """A joint PD towards a set point, in Python (the kernels call it back)."""

    name = "joint_pd"

    def __init__(self, theta_ref, kp=2e5, kd=2e6):
        self.theta_ref, self.kp, self.kd = np.asarray(theta_ref, dtype=float), kp, kd

    def output(self, t, y, z):
        return self.kp * (self.theta_ref - y.theta) - self.kd * y.theta_dot, np.zeros(0)


class Ramp(Controller):
    """τ = c t: a law whose held value shows the sample it was computed at."""

    name = "ramp"

    def output(self, t, y, z):
        return np.full(6, 100.0 * t), np.zeros(0)


class Integrator(Controller):
    """ż = 1: its state after k samples is k T (forward Euler of the law's own ż)."""

    n_states = 1
    name = "integrator"

    def output(self, t, y, z):
        return np.zeros(6), np.ones(1)


@pytest.fixture(scope="module")
def rigid():
    return flexpin.srms(flexible=False, payload=flexpin.Payload.paper())


def test_zero_order_hold_of_the_torque(rigid):
    res = flexpin.simulate(rigid, Ramp(), 0.2, control_rate=50.0, dt_out=0.005)
    assert res.status == "ok"
    t_k = np.floor(res.t * 50.0 + 1e-9) / 50.0  # the last sample at or before t
    assert_allclose(res.tau, 100.0 * t_k[:, None] * np.ones(6), rtol=0, atol=1e-12)
    # samples at 0, 0.02 … 0.18 s drive the run; the one at t_final = 0.2 s is recorded
    assert res.stats["n_samples"] == 11 and res.stats["control_rate"] == 50.0
    assert_allclose(res.extra["sample_t"], np.arange(11) / 50.0, rtol=0, atol=1e-15)


def test_the_laws_state_advances_by_forward_euler(rigid):
    res = flexpin.simulate(rigid, Integrator(), 0.1, control_rate=100.0, dt_out=0.01)
    # z held at the samples: z_k = k T
    assert_allclose(res.z[:, 0], np.floor(res.t * 100 + 1e-9) / 100.0, rtol=0, atol=1e-12)


def test_compiled_and_python_paths_agree(arm):
    # (gentle gains: the shoulder's hub sees ~1.6 kg m² at high frequency through the flexible boom,
    # so a sampled joint-rate gain k_d needs k_d T / J well below 2)
    ctrl = JointPD(np.full(6, 0.01), kp=2e2, kd=5e2)
    fast = flexpin.simulate(arm, ctrl, 0.1, control_rate=1000.0)
    slow = flexpin.simulate(arm, ctrl, 0.1, control_rate=1000.0, compiled=False)
    assert fast.stats["compiled"] and not slow.stats["compiled"]
    assert fast.status == slow.status == "ok"
    assert_allclose(fast.q, slow.q, rtol=0, atol=1e-6)
    assert_allclose(fast.extra["sample_tau"], slow.extra["sample_tau"], rtol=1e-6, atol=1e-3)


def test_a_fast_loop_tends_to_the_continuous_law_at_first_order(rigid):
    """The ZOH delays the torque by T/2 on average: the deviation from the continuous run falls
    in proportion to T (gains whose fastest closed-loop pole, k_d / 634 kg m² ≈ 32 s⁻¹ on the
    payload-fixed folding mode of the arm, is well inside the sampled loop's stability limit)."""
    ctrl = JointPD(np.full(6, 0.01), kp=2e3, kd=2e4)
    cont = flexpin.simulate(rigid, ctrl, 0.5)
    dev = {}
    for rate in (250.0, 500.0, 1000.0):
        res = flexpin.simulate(rigid, ctrl, 0.5, control_rate=rate)
        assert res.status == "ok"
        dev[rate] = np.abs(res.q[:, :6] - cont.q[:, :6]).max()
    assert dev[1000.0] < dev[500.0] < dev[250.0]
    assert 1.6 < dev[250.0] / dev[500.0] < 2.4  # O(T)
    assert 1.6 < dev[500.0] / dev[1000.0] < 2.4


def test_a_stiff_derivative_term_does_not_survive_slow_sampling(rigid):
    """k_d = 2e6 N m s/rad on the arm's folding mode (inertia 634 kg m² with the payload held):
    a continuous pole at −k_d/J ≈ −3 200 s⁻¹, stable sampled only for T < 2J/k_d ≈ 0.63 ms."""
    M = rigid.mass_matrix(np.zeros(6))
    assert 600 < np.linalg.eigvalsh(M)[0] < 700
    ctrl = JointPD(np.full(6, 0.01), kp=2e5, kd=2e6)
    cont = flexpin.simulate(rigid, ctrl, 0.3)
    fast = flexpin.simulate(rigid, ctrl, 0.3, control_rate=4000.0)
    slow = flexpin.simulate(rigid, ctrl, 0.3, control_rate=500.0)
    assert np.abs(fast.q - cont.q).max() < 1e-4
    assert np.abs(slow.q - cont.q).max() > 0.1  # the sampled loop ran away


def test_built_in_law_runs_digitally(arm):
    """The fixed-parameter μ-tip law has a fast pole (−1.6e4 s⁻¹, its (1 − μ) J_θᵀ K_d J_θ θ̇ term):
    at 20 kHz the sampled law follows the continuous one."""
    traj = flexpin.CycloidalTrajectory.paper(arm.rigid)
    ctrl = make_controller("fixed", arm, traj, _design_gains(None, arm.payload, traj))
    cont = flexpin.simulate(arm, ctrl, 0.2)
    res = flexpin.simulate(arm, ctrl, 0.2, control_rate=20000.0)
    assert res.status == "ok" and res.stats["compiled"]
    assert np.abs(res.tip_pose - cont.tip_pose).max() < 1e-4


def _y(rng):
    return Measurement(rng.normal(size=6), rng.normal(size=6), rng.normal(size=6), rng.normal(size=6))


def test_noise_is_seeded_per_signal_and_quantisation_rounds(rng):
    y = _y(rng)
    both = SampledLaw(Ramp(), DigitalLoop(100.0, noise={"theta": 1e-3, "rho": 2e-3}, seed=7), 6)
    rho_only = SampledLaw(Ramp(), DigitalLoop(100.0, noise={"rho": 2e-3}, seed=7), 6)
    again = SampledLaw(Ramp(), DigitalLoop(100.0, noise={"theta": 1e-3, "rho": 2e-3}, seed=7), 6)
    other = SampledLaw(Ramp(), DigitalLoop(100.0, noise={"theta": 1e-3, "rho": 2e-3}, seed=8), 6)
    a, b, c, d = both.measure(y), rho_only.measure(y), again.measure(y), other.measure(y)
    assert_allclose(a.rho, b.rho, rtol=0, atol=0)  # ρ's stream does not depend on θ's noise
    assert_allclose(a.theta, c.theta, rtol=0, atol=0) and not np.allclose(a.theta, d.theta)
    assert_allclose(b.theta, y.theta, rtol=0, atol=0)  # no noise on θ there
    assert 0 < np.abs(a.theta - y.theta).max() < 5e-3
    q = SampledLaw(Ramp(), DigitalLoop(100.0, quantization={"theta": 1e-3, "rho_dot": [1e-2] * 6}), 6).measure(y)
    assert_allclose(q.theta / 1e-3, np.round(y.theta / 1e-3), rtol=0, atol=1e-9)
    assert_allclose(q.rho_dot / 1e-2, np.round(y.rho_dot / 1e-2), rtol=0, atol=1e-9)
    assert np.abs(q.theta - y.theta).max() <= 0.5e-3 + 1e-15


def test_torque_limits_saturate_and_are_recorded(rigid):
    res = flexpin.simulate(rigid, Ramp(), 0.2, control_rate=50.0, digital=DigitalLoop(50.0, torque_limit=10.0))
    assert np.abs(res.tau).max() <= 10.0
    sat = res.extra["saturated"]
    assert sat.shape == res.tau.shape
    # the command 100 t exceeds 10 N m from t = 0.1 s on (the samples at 0.12 s, 0.14 s …)
    assert_allclose(sat[:, 0], res.extra["tau_command"][:, 0] > 10.0)
    assert sat[res.t >= 0.12].all() and not sat[res.t < 0.1].any()


def test_bad_digital_settings_are_refused(rigid):
    for kwargs, match in [
        (dict(rate=0.0), "digital.rate"),
        (dict(rate=100.0, noise={"q_e": 1.0}), "digital.noise.q_e: unknown signal"),
        (dict(rate=100.0, noise={"theta": -1.0}), "digital.noise.theta: a standard deviation must be >= 0"),
        (dict(rate=100.0, quantization={"rho": 0.0}), "digital.quantization.rho: must be > 0"),
        (dict(rate=100.0, torque_limit=-5.0), "digital.torque_limit"),
        (dict(rate=100.0, seed=-1), "digital.seed"),
    ]:
        with pytest.raises(flexpin.InputError, match=match):
            DigitalLoop(**kwargs)
    with pytest.raises(flexpin.InputError, match="digital.torque_limit: expected 1 or 6"):
        flexpin.simulate(rigid, Ramp(), 0.1, digital=DigitalLoop(100.0, torque_limit=[1.0, 2.0]))
    with pytest.raises(flexpin.InputError, match="a plain torque function"):
        flexpin.simulate(rigid, lambda t, q, v: np.zeros(6), 0.1, control_rate=100.0)
    with pytest.raises(flexpin.InputError, match="control_rate: 50 Hz differs"):
        flexpin.simulate(rigid, Ramp(), 0.1, control_rate=50.0, digital=DigitalLoop(100.0))
