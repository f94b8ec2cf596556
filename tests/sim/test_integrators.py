"""The stiff integrators against problems with known answers (issue 7)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm

import flexpin
from flexpin.sim.integrators import RODAS4, RODAS5P, ROS4, Rosenbrock
from flexpin.sim.closed_loop import _ClosedLoop
from flexpin.sim.simulation import simulate


def _run(solver):
    while solver.status == "running":
        solver.step()
    return solver


@pytest.mark.parametrize("tableau", [RODAS4, RODAS5P, ROS4], ids=lambda t: t.name)
def test_stiff_linear_oscillator_matches_matrix_exponential(tableau):
    """y' = A y with an undamped 3 000 rad/s oscillator, a 35 rad/s one and a −10⁴ s⁻¹ pole —
    the spectrum of flexpin's closed loop — against expm(A t) y0."""
    w1, w2, lam = 3000.0, 35.0, -1.0e4
    A = np.zeros((5, 5))
    A[0, 1], A[1, 0] = 1.0, -(w1**2)
    A[2, 3], A[3, 2] = 1.0, -(w2**2)
    A[4, 4] = lam
    A[4, 2] = 50.0  # couple the pole to the slow mode
    y0 = np.array([1e-6, 0.0, 0.1, 0.0, 1.0])
    t_end = 2.0
    exact = expm(A * t_end) @ y0
    # the slow states at 1e-12; the fast oscillator (amplitude 1e-6) in flexpin's energy norm
    # (flexpin.sim.tolerances: its rate weighted by 1/ω): it is left unresolved — with atol 1e-12
    # on it too the integrator resolved all 6 000 of its periods (~100 000 steps, 1–2 min a tableau)
    atol = np.array([1e-6, 1e-6 * w1, 1e-12, 1e-12, 1e-12])
    s = _run(Rosenbrock(lambda t, y: A @ y, lambda t, y: A, 0.0, y0, t_end, rtol=1e-9, atol=atol, tableau=tableau))
    # slow mode to the tolerance; the unresolved 3 000 rad/s mode is damped (L-stability), never amplified
    np.testing.assert_allclose(s.y[2:], exact[2:], rtol=0, atol=1e-7)
    assert np.hypot(s.y[0], s.y[1] / w1) <= 0.1 * np.hypot(y0[0], y0[1] / w1)


@pytest.mark.parametrize("tableau", [RODAS4, RODAS5P, ROS4], ids=lambda t: t.name)
def test_observed_order_on_a_nonlinear_nonautonomous_problem(tableau):
    """Fixed steps h, h/2, h/4: the error falls by ≈ 2^p per halving (observed order in
    [p − 0.4, p + 1]; RODAS4 and ROS4 p = 4, Rodas5P p = 5)."""

    def f(t, y):
        return np.array([-(y[0] ** 2) * np.sin(t) + y[1], -y[1] + np.cos(3 * t)])

    def jac(t, y):
        return np.array([[-2 * y[0] * np.sin(t), 1.0], [0.0, -1.0]])

    ref = solve_ivp(f, (0, 2), [1.0, 0.5], method="DOP853", rtol=1e-13, atol=1e-13).y[:, -1]
    errs = []
    for N in (20, 40, 80):
        s = Rosenbrock(f, jac, 0.0, [1.0, 0.5], 2.0, rtol=1.0, atol=1e6, h0=2.0 / N, tableau=tableau)
        s.fac_max, s.safety = 1.0, 1e9  # hold the step fixed
        errs.append(np.abs(_run(s).y - ref).max())
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    p = tableau.order
    assert np.all((orders > p - 0.4) & (orders < p + 1.0)), orders


@pytest.fixture(scope="module")
def closed_loop():
    arm = flexpin.srms(payload=flexpin.Payload.paper())
    traj = flexpin.CycloidalTrajectory.paper(arm.rigid)
    from flexpin.experiment.cases import _design_gains

    gains = _design_gains(None, arm.payload, traj)  # the paper's K_d and Γ for this payload
    return arm, traj, gains


def test_closed_loop_jacobian_matches_finite_differences(closed_loop):
    arm, traj, gains = closed_loop
    ctrl = flexpin.make_controller("adaptive", arm.rigid, traj, gains, a=arm.payload.params)
    loop = _ClosedLoop(arm, ctrl)
    rng = np.random.default_rng(0)
    x = np.concatenate(
        [
            rng.normal(size=arm.nq) * 0.02 + np.r_[np.full(6, 0.1), np.zeros(arm.n_modes)],
            rng.normal(size=arm.nq) * 0.02,
            arm.payload.params * 0.5,
        ]
    )
    J = loop.jacobian(5.0, x)
    Jfd = np.zeros_like(J)
    for i in range(x.size):
        h = 1e-6 * max(1.0, abs(x[i]))
        e = np.zeros(x.size)
        e[i] = h
        Jfd[:, i] = (loop(5.0, x + e) - loop(5.0, x - e)) / (2 * h)
    # central differences: truncation ~h² and round-off ~eps·|f|/h; 1e-5 of the matrix norm
    assert np.linalg.norm(J - Jfd) <= 1e-5 * np.linalg.norm(Jfd)


def test_rodas4_agrees_with_scipy_radau_on_the_closed_loop(closed_loop):
    """1 s of the adaptive paper run: RODAS4 and scipy's Radau, both at rtol = 1e-9."""
    arm, traj, gains = closed_loop

    def ctrl():
        return flexpin.make_controller("adaptive", arm.rigid, traj, gains, a=arm.payload.params)

    a = simulate(arm, ctrl(), 1.0, rtol=1e-9, method="rodas4")
    b = simulate(arm, ctrl(), 1.0, rtol=1e-9, method="radau")
    assert a.ok and b.ok
    np.testing.assert_allclose(a.tip_pose, b.tip_pose, rtol=0, atol=1e-8)
    np.testing.assert_allclose(a.z, b.z, rtol=1e-6, atol=1e-6 * np.abs(b.z).max())


@pytest.mark.parametrize("tableau", [RODAS4, RODAS5P, ROS4], ids=lambda t: t.name)
def test_dense_output_is_third_order_accurate_inside_steps(tableau):
    """y' = −y + sin t: the interpolant between accepted steps against the exact solution."""

    def exact(t):
        return 1.5 * np.exp(-t) + 0.5 * (np.sin(t) - np.cos(t))

    errs = []
    for N in (10, 20, 40):
        s = Rosenbrock(
            lambda t, y: -y + np.sin(t),
            lambda t, y: -np.eye(1),
            0.0,
            [1.0],
            2.0,
            rtol=1.0,
            atol=1e6,
            h0=2.0 / N,
            tableau=tableau,
        )
        s.fac_max, s.safety = 1.0, 1e9
        e = 0.0
        while s.status == "running":
            s.step()
            for th in (0.25, 0.5, 0.75):
                tm = s.t_old + th * (s.t - s.t_old)
                e = max(e, abs(s.dense(tm)[0] - exact(tm)))
        errs.append(e)
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(orders > 2.7), orders


def test_a_rejected_step_is_retried_at_the_size_its_error_asks_for():
    """Step-size control after rejections (as Hairer and Wanner's RODAS): the retry is h times
    clip(0.9 / err^(1/4), 0.2, 6), after a second rejection in a row too (not h/10), and the step
    after a rejection does not grow."""
    lam = -50.0
    attempts = []

    class Logged(Rosenbrock):
        def _attempt(self, t, y, f0, J, dfdt, h):
            out = super()._attempt(t, y, f0, J, dfdt, h)
            attempts.append((t, h, out[1]))
            return out

    # a first step of 1 s on y' = λ y + sin(20 t) at rtol 1e-10: rejected several times in a row
    s = Logged(
        lambda t, y: lam * y + np.sin(20 * t),
        lambda t, y: np.array([[lam]]),
        0.0,
        np.array([1.0]),
        2.0,
        rtol=1e-10,
        atol=1e-10,
        h0=1.0,
    )
    _run(s)
    clip = lambda e: min(6.0, max(0.2, 0.9 / e**0.25))  # noqa: E731
    rejected = in_a_row = 0
    for (t0, h0, e0), (t1, h1, e1), (_, h2, _) in zip(attempts, attempts[1:], attempts[2:] + [(0, np.inf, 0)]):
        if e0 > 1.0:  # rejected: retried from the same point at the size its error asks for
            assert t1 == t0
            np.testing.assert_allclose(h1, h0 * clip(e0), rtol=1e-15)
            rejected += 1
            in_a_row += e1 > 1.0
            if e1 <= 1.0:  # the step accepted after a rejection: the next one is no larger
                assert h2 <= h1
    assert in_a_row >= 2  # (the case the rule is about)
    assert s.stats.n_rejected == rejected


@pytest.mark.parametrize("tableau", [RODAS4, RODAS5P, ROS4], ids=lambda t: t.name)
@pytest.mark.parametrize("lam", [-3.0, -3e3, 3e3j])
def test_the_filtered_error_estimate_is_the_estimate_after_the_methods_damping(tableau, lam):
    """``filter_error``: the estimate e measured as (I − hγJ)⁻¹ e.  On y' = λ y (as the real
    2×2 system of λ, λ̄ for an undamped oscillator) that divides every component by 1 − hγλ: a
    smooth component (|hγλ| ≪ 1) keeps its estimate, an unresolved stiff one (|hγλ| ≫ 1) is
    measured after the L-stable method's damping."""
    if np.iscomplexobj(lam):
        w = abs(lam)
        A = np.array([[0.0, w], [-w, 0.0]])
    else:
        A = np.array([[lam]])
    y0 = np.ones(A.shape[0])
    h = 1e-2
    errs = []
    for filt in (False, True):
        s = Rosenbrock(
            lambda t, y: A @ y, lambda t, y: A, 0.0, y0, 1.0, rtol=1e-6, atol=1e-6, filter_error=filt, tableau=tableau
        )
        errs.append(s._attempt(0.0, y0, A @ y0, A.copy(), np.zeros_like(y0), h)[1])
    # |1 − hγλ| for both components of the oscillator (|1 − hγ(±iw)|, the rotation aside)
    np.testing.assert_allclose(errs[1], errs[0] / abs(1.0 - h * tableau.gamma * lam), rtol=1e-10)
