"""The compiled closed loop (flexpin._kernels.closed_loop, .rosenbrock) against the Python evaluation path.

The compiled path must be the same arithmetic: f(t, x) and ∂f/∂x equal to rounding, the
q-eliminated linear solve equal to a dense solve, and whole runs equal step for step.
"""

from types import SimpleNamespace

import numpy as np
import pytest
from numba import njit
from numpy.testing import assert_array_equal

import flexpin
from flexpin._kernels import closed_loop as CK
from flexpin._kernels import rosenbrock as RB
from flexpin._kernels.calls import call_kernel
from flexpin._kernels.layouts import TRUE_JACOBIAN
from flexpin.experiment.diagnostics import _TrueJacobianFixedLaw
from flexpin.sim.integrators import RODAS4, Rosenbrock

from conftest import random_state

from flexpin.sim.closed_loop import _ClosedLoop  # noqa: E402
from flexpin.sim.simulation import _as_controller  # noqa: E402

sim = SimpleNamespace(_ClosedLoop=_ClosedLoop, _as_controller=_as_controller)


@pytest.fixture(scope="module")
def setup(arm):
    kin = arm.rigid
    traj = flexpin.CycloidalTrajectory.paper(kin)
    gains = flexpin.PaperGains.design(arm.payload, traj)
    laws = {
        name: flexpin.make_controller(name, kin, traj, gains, a=arm.payload.params)
        for name in ("pd", "fixed", "adaptive")
    }
    laws["joint_pd"] = flexpin.JointPDController(traj, 2e5, 2e6)
    laws["as_printed"] = flexpin.AdaptiveController(kin, traj, gains, eq30="as_printed")
    # the truth-side diagnostic (a torque callable that reads q_e), compiled as kind TRUE_JACOBIAN
    laws["true_jacobian"] = sim._as_controller(_TrueJacobianFixedLaw(arm, laws["fixed"]))
    return kin, traj, gains, laws


def _state(arm, nz, rng):
    """Joints near the manoeuvre's mid-point, elastic states of 10 J per mode (conftest.random_state)."""
    q, v = random_state(arm, rng, theta_scale=0.05, elastic_energy=10.0, rate=0.02)
    q[: arm.n_joints] += 0.2
    return np.concatenate([q, v, arm.payload.params * 0.5 if nz else np.zeros(0)])


def _loops(arm, ctrl):
    py = sim._ClosedLoop(arm, ctrl)
    cl = sim._ClosedLoop(arm, ctrl)
    cl.use_compiled(ctrl._law_data())
    return py, cl


@pytest.mark.parametrize("law", ["pd", "fixed", "adaptive", "joint_pd", "as_printed", "true_jacobian"])
def test_f_and_jacobian_equal_the_python_path(arm, setup, law):
    ctrl = setup[3][law]
    assert ctrl._law_data() is not None
    py, cl = _loops(arm, ctrl)
    rng = np.random.default_rng(3)
    for t in (0.0, 7.3, 20.0, 25.0):
        x = _state(arm, py.nz, rng)
        f_py, f_cl = py(t, x), cl(t, x)
        np.testing.assert_allclose(f_cl, f_py, rtol=1e-11, atol=1e-11 * np.abs(f_py).max())
        J_py, dfdt_py = py.jacobian_and_time_derivative(t, x)
        J_cl, dfdt_cl = cl.jacobian_and_time_derivative(t, x)
        # the truth-side law's torque derivatives (and every law's ∂/∂t) are forward differences
        # (steps 1e-7 relative) on both paths, of evaluations that differ by rounding — for that
        # law, Ĵ_θ(θ, q_e) from the chain kernel against Pinocchio's: they agree to the
        # differences' own accuracy, ~1e-7 relative (ample for the Rosenbrock matrix)
        tol_J, tol_t = (1e-6, 1e-6) if law == "true_jacobian" else (1e-10, 1e-7)
        np.testing.assert_allclose(J_cl, J_py, rtol=0, atol=tol_J * np.abs(J_py).max())
        np.testing.assert_allclose(dfdt_cl, dfdt_py, rtol=0, atol=tol_t * max(np.abs(dfdt_py).max(), 1e-12))
        # the kernel's own evaluation (what the step attempts use) returns the same f
        out = CK.closed_loop_f(*cl._kargs, float(t), x)
        np.testing.assert_allclose(out[0], f_py, rtol=1e-11, atol=1e-11 * np.abs(f_py).max())


@njit
def _truth_torque_from_python(plant, law, t, q, v):
    # (CK._truth_torque is kernel_only: only kernels call it, so Python reaches it through a kernel)
    return call_kernel(CK._truth_torque, plant, law, t, q, v)


def test_true_jacobian_law_equals_the_torque_callable(arm, setup):
    """The compiled TRUE_JACOBIAN law (Ĵ_θ(θ, q_e) from the chain's tip Jacobian) = the numpy
    callable of experiment.py (Pinocchio's frame Jacobian), at states with real deflections."""
    law = setup[3]["true_jacobian"]
    packed = law._law_data()
    assert packed.kind == TRUE_JACOBIAN
    rng = np.random.default_rng(11)
    for t in (2.0, 11.0, 24.0):
        q, v = random_state(arm, rng, theta_scale=0.3, elastic_energy=100.0, rate=0.02)
        ref = law.fn(t, q, v)
        tau = _truth_torque_from_python(arm._chain, packed, t, q, v)
        np.testing.assert_allclose(tau, ref, rtol=0, atol=1e-11 * np.abs(ref).max())
        # and q_e matters: the rigid-Jacobian law differs at the same state
        y = sim._ClosedLoop(arm, setup[3]["fixed"]).measurement(q, v)
        tau_fixed, _ = setup[3]["fixed"].output(t, y, np.zeros(0))
        assert np.abs(tau - tau_fixed).max() > 1e-6 * np.abs(ref).max()


@pytest.mark.parametrize("law", ["fixed", "true_jacobian"])
def test_euler_singularity_is_explained_on_both_paths(setup, law):
    """A run into the 3-2-1 Euler singularity (θ1 → π/2 on the rigid SRMS): the Python path raises
    SingularityError in a stage and reports it; the compiled stages come back NaN and the step
    size collapses — the compiled path must give the same explanation, not "step size underflow"."""
    rigid = flexpin.srms(flexible=False, payload=flexpin.Payload.paper())
    kin, traj, gains, laws = setup
    q0, v0 = np.zeros(rigid.nq), np.zeros(rigid.nq)
    if law == "fixed":  # the desired path crosses it at t = 10 s (θ1 = π/2 mid-way)
        through = flexpin.CycloidalTrajectory(kin, [np.pi, 0, 0, 0, 0, 0], 20.0)
        ctrl, t_final, t_max = flexpin.FixedParameterController(kin, through, gains, a=rigid.payload.params), 12.0, 10.0
    else:  # the tip itself, thrown through it (the truth-side law follows it)
        ctrl = sim._as_controller(_TrueJacobianFixedLaw(rigid, laws["fixed"]))
        q0[0], v0[0] = np.pi / 2 - 0.02, 0.5
        t_final, t_max = 0.2, 0.1
    for compiled in (True, False):
        r = flexpin.simulate(rigid, ctrl, t_final, q0=q0, v0=v0, compiled=compiled)
        assert r.stats["compiled"] == compiled
        assert r.status == "failed" and "Euler singularity" in r.message, (compiled, r.message)
        assert r.t_end < t_max


def test_q_eliminated_solve_equals_a_dense_solve(arm, setup):
    ctrl = setup[3]["adaptive"]
    _, cl = _loops(arm, ctrl)
    x = _state(arm, 10, np.random.default_rng(5))
    cl(3.0, x)
    J, _ = cl.jacobian_and_time_derivative(3.0, x)
    n = arm.nq
    assert np.array_equal(J[:n, :n], np.zeros((n, n))) and np.array_equal(J[:n, n : 2 * n], np.eye(n))
    r = np.random.default_rng(6).normal(size=J.shape[0])
    for h in (1e-5, 1e-3, 0.05):
        c = 1.0 / (h * RODAS4.gamma)
        G = RB.reduced_matrix(J, c, n)
        piv = np.empty(G.shape[0], dtype=np.int64)
        assert RB._lu_factor(G, piv)
        k = RB.reduced_solve(G, piv, J, c, n, r.copy())
        A = c * np.eye(J.shape[0]) - J
        # backward stable like LAPACK's dense solve: a normwise residual at rounding level (the
        # matrix's condition number reaches 1e16 at h = 0.05, so the two solutions themselves
        # may differ by cond × eps)
        k_ref = np.linalg.solve(A, r)
        res = np.abs(A @ k - r).max() / (np.abs(A).max() * np.abs(k).max())
        res_ref = np.abs(A @ k_ref - r).max() / (np.abs(A).max() * np.abs(k_ref).max())
        assert res < 1e-15 and res < 10 * res_ref + 1e-18, (h, res, res_ref)
        bound = 10 * np.linalg.cond(A) * np.finfo(float).eps
        assert np.abs(k - k_ref).max() <= bound * np.abs(k_ref).max()


@pytest.mark.parametrize("filt", [False, True], ids=["raw", "filtered"])
def test_attempt_equals_the_python_attempt(arm, setup, filt):
    """One RODAS4 attempt: compiled (q-eliminated LU, compiled stages) = Python (LAPACK, f calls),
    with the error estimate itself and with the filtered one, (I − hγJ)⁻¹ e."""
    ctrl = setup[3]["adaptive"]
    py, cl = _loops(arm, ctrl)
    x = _state(arm, 10, np.random.default_rng(7))
    t = 4.0
    atol = np.full(x.size, 1e-6)
    f0 = py(t, x)
    J, dfdt = py.jacobian_and_time_derivative(t, x)
    for h in (1e-4, 3e-4, 1e-3):  # (larger steps blow this random state's stages up to NaN on both paths)
        ref = Rosenbrock(
            py,
            py.jacobian_and_time_derivative,
            t,
            x,
            30.0,
            rtol=1e-6,
            atol=atol,
            jac_gives_dfdt=True,
            filter_error=filt,
        )
        y_py, err_py, hk_py = ref._attempt(t, x, f0, J, dfdt, h)
        tab = RODAS4
        start = CK.closed_loop_f(*cl._kargs, t, x)
        ok, y_cl, err_cl, hk_cl, ne, end = RB.rosenbrock_attempt(
            *cl._kargs,
            tab.gamma,
            tab.alpha,
            tab.gamma_i,
            tab.A,
            tab.C,
            tab.M,
            tab.E,
            tab.H,
            np.array(tab.new_f),
            t,
            x,
            f0,
            J,
            dfdt,
            h,
            1e-6,
            atol,
            filt,
            start,
        )
        assert ok
        dy_py = y_py - x
        assert np.all(np.isfinite(dy_py)) and np.isfinite(err_py)
        # two factorisations of the same matrix: the increments may differ by cond(G) × eps
        cond = np.linalg.cond(np.eye(x.size) / (h * RODAS4.gamma) - J)
        assert np.abs((y_cl - x) - dy_py).max() <= 10 * cond * np.finfo(float).eps * np.abs(dy_py).max(), h
        assert err_cl == pytest.approx(err_py, rel=1e-6)
        if err_cl <= 1.0:  # accepted: the end point evaluated (the next step's first stage)
            assert ne == sum(tab.new_f[1:]) + 1
            for a, b in zip(end, CK.closed_loop_f(*cl._kargs, t + h, y_cl)):
                assert_array_equal(a, b)
        else:  # rejected: the start handed back, nothing evaluated for it
            assert ne == sum(tab.new_f[1:])
            for a, b in zip(end, start):
                assert_array_equal(a, b)
    # a step far too long for this state: rejected, the start handed back, no end point evaluated
    ok, _, err, _, ne, end = RB.rosenbrock_attempt(
        *cl._kargs,
        tab.gamma,
        tab.alpha,
        tab.gamma_i,
        tab.A,
        tab.C,
        tab.M,
        tab.E,
        tab.H,
        np.array(tab.new_f),
        t,
        x,
        f0,
        J,
        dfdt,
        0.5,
        1e-6,
        atol,
        filt,
        start,
    )
    assert ok and not err <= 1.0 and ne == sum(tab.new_f[1:])
    for a, b in zip(end, start):
        assert_array_equal(a, b)
        assert np.abs(hk_cl - hk_py).max() <= 10 * cond * np.finfo(float).eps * np.abs(hk_py).max(), h


@pytest.mark.parametrize("law", ["pd", "adaptive", "joint_pd", "as_printed", "true_jacobian"])
def test_whole_runs_agree_step_for_step(arm, setup, law):
    """2 s of the paper's manoeuvre: the same steps and evaluations, and histories that differ by
    less than 1/20 of the integration error itself (measured against an rtol = 1e-9 run): the
    rounding differences of the two implementations grow along the undamped stretch modes, but
    stay far below what the tolerance allows (measured: 60–3 000 times below)."""
    ctrl = setup[3][law]
    a = flexpin.simulate(arm, ctrl, 2.0, compiled=True)
    b = flexpin.simulate(arm, ctrl, 2.0, compiled=False)
    ref = flexpin.simulate(arm, ctrl, 2.0, rtol=1e-9)
    assert a.stats["compiled"] and not b.stats["compiled"]
    assert a.ok and b.ok and ref.ok
    for k in ("n_steps", "nfev", "njev", "n_rejected"):
        assert a.stats[k] == b.stats[k], k
    for name in ("q", "v", "z", "tau", "tip_pose", "tip_velocity"):
        A, B, R = getattr(a, name), getattr(b, name), getattr(ref, name)
        if B.size:
            assert np.abs(A - B).max() <= 0.05 * np.abs(B - R).max(), name


def test_other_laws_are_called_back_from_the_compiled_loop(arm, setup):
    """A law with no packed form (a torque function, a controller configured beyond the kernels'
    μ-tip law, a subclass) runs on the compiled plant, called back (flexpin.sim.python_law);
    Radau and compiled=False keep the Python evaluation path."""
    kin, traj, gains, laws = setup
    pd = laws["pd"]
    fn = flexpin.simulate(arm, lambda t, q, v: -2e5 * q[:6] - 2e6 * v[:6], 0.05)
    assert fn.stats["compiled"]
    rho = flexpin.PDController(kin, traj, gains, P_t_of="rho")
    assert rho._law_data() is None
    assert flexpin.simulate(arm, rho, 0.05).stats["compiled"]
    assert not flexpin.simulate(arm, rho, 0.05, compiled=False).stats["compiled"]
    assert not flexpin.simulate(arm, pd, 0.05, method="radau").stats["compiled"]

    class Subclassed(flexpin.PDController):  # may change output(): never compiled
        pass

    assert Subclassed(kin, traj, gains)._law_data() is None
    assert flexpin.simulate(arm, pd, 0.05).stats["compiled"]


@pytest.mark.parametrize("law", ["pd", "fixed", "adaptive", "as_printed"])
def test_signals_and_divergence_checks_equal_the_python_path(arm, setup, law):
    """signals_many (one compiled call) = signals() per sample; diverged() compiled = numpy."""
    ctrl = setup[3][law]
    res = flexpin.simulate(arm, ctrl, 1.0, dt_out=0.05)
    n = arm.n_joints
    sig = ctrl.signals_many(res.t, res.q[:, :n], res.v[:, :n], res.tip_pose, res.tip_velocity, res.z)
    for i in (0, 7, len(res.t) - 1):
        y = flexpin.Measurement(res.q[i, :n], res.v[i, :n], res.tip_pose[i], res.tip_velocity[i])
        rho_d, rho_dot_d, e, s_mu, F = ctrl.signals(float(res.t[i]), y, res.z[i])
        for k, ref in enumerate((rho_d, rho_dot_d, None, None, e, s_mu)):
            if ref is not None:
                np.testing.assert_allclose(sig[k, i], ref, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(sig[2, i], res.tip_pose[i] - rho_d, rtol=0, atol=1e-12)
        np.testing.assert_allclose(sig[6, i, :3], res.tip_pose[i, :3] - F[:3], rtol=0, atol=1e-12)
    # divergence: a displaced tip trips the same bound on both paths, with the same message
    y = flexpin.Measurement(
        res.q[-1, :n], res.v[-1, :n], res.tip_pose[-1] + np.r_[2.5, 0, 0, 0, 0, 0], res.tip_velocity[-1]
    )
    z = res.z[-1] * (500.0 if ctrl.adaptive else 1.0)
    msg = ctrl.diverged(1.0, y, z)
    cyc, ctrl._cycloid = ctrl._cycloid, None
    try:
        assert ctrl.diverged(1.0, y, z) == msg
        assert msg.startswith("tip position error")
        y_ok = flexpin.Measurement(res.q[-1, :n], res.v[-1, :n], res.tip_pose[-1], res.tip_velocity[-1])
        ref_ok = ctrl.diverged(1.0, y_ok, res.z[-1])
    finally:
        ctrl._cycloid = cyc
    assert ctrl.diverged(1.0, y_ok, res.z[-1]) == ref_ok is None
    y_nan = flexpin.Measurement(res.q[-1, :n], res.v[-1, :n] * np.nan, res.tip_pose[-1], res.tip_velocity[-1])
    assert "NaN" in ctrl.diverged(1.0, y_nan, res.z[-1])


@pytest.mark.parametrize("how", ["tip_bound", "elastic_bound", "estimate_bound"])
def test_compiled_divergence_stops_where_the_python_loop_does(arm, setup, how):
    """A run stopped by a divergence check: the same step, time, message and samples."""
    kin, traj, gains, _ = setup
    kw = {}
    if how == "elastic_bound":
        ctrl = flexpin.make_controller("adaptive", kin, traj, gains)
        kw["elastic_bound"] = 2e-4
    else:
        bounds = (
            flexpin.control.DivergenceBounds(position_error=5e-3)
            if how == "tip_bound"
            else flexpin.control.DivergenceBounds(estimate_factor=1e-3)
        )
        ctrl = flexpin.make_controller("adaptive", kin, traj, gains, bounds=bounds)
    a = flexpin.simulate(arm, ctrl, 3.0, compiled=True, **kw)
    b = flexpin.simulate(arm, ctrl, 3.0, compiled=False, **kw)
    assert a.status == b.status == "diverged"
    # the same reason (and parameter); the printed time and value may differ in their last digit
    reason = lambda r: r.message.split(": ", 1)[1].split(" = ")[0].split(" exceeded")[0]  # noqa: E731
    assert reason(a) == reason(b) and len(a.t) == len(b.t)
    # the step sizes follow the error estimate, whose rounding differs between the two
    # factorisations (it is a difference of large stages), and the check runs once per step: the
    # time of divergence is defined to within a step
    assert abs(a.t_end - b.t_end) <= 0.1 * a.t_end / a.stats["n_steps"]
    assert {
        "tip_bound": "tip position error",
        "elastic_bound": "elastic coordinate",
        "estimate_bound": "parameter estimate",
    }[how] in a.message
    assert a.stats["n_steps"] == b.stats["n_steps"]
    # within 1 % of the absolute tolerance the integrator works to (atol = rtol = 1e-6 m, rad)
    assert np.abs(a.q - b.q).max() <= 1e-2 * 1e-6
