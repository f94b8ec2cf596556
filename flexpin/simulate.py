"""Closed-loop integration of the truth model, divergence detection, and :class:`Result`.

State x = col{q, v, z}: coordinates, velocities and the controller's internal states.
The closed loop is stiff (undamped stretch/torsion modes near 1 100–2 900 rad/s, controller
damping poles near −10⁴ s⁻¹), so the default integrator is the L-stable Rosenbrock method
RODAS4 (:mod:`flexpin.integrators`) with the exact Jacobian of :meth:`_ClosedLoop.jacobian`
(Pinocchio's RNEA and frame-velocity derivatives, the controller's analytic Jacobian);
scipy's Radau IIA is available as ``method="radau"``.
"""
from __future__ import annotations

import ctypes
import gc
import sys
import threading
import time
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from . import _aot
from ._checks import positive, vector
from .arm import FlexibleArm
from .errors import InputError, SingularityError
from .integrators import RODAS4, RODAS5P, ROS4, Rosenbrock
from .interfaces import Controller, Measurement, TorqueFunction


@dataclass
class Result:
    """Time histories of one simulation (one row per output time).

    Attributes
    ----------
    t : (N,) ; q, v : (N, nq) ; z : (N, n_states) ; tau : (N, n_joints)
    tip_pose, tip_velocity : (N, 6)   ρ and ρ̇ of the flexible tip.
    status : "ok", "diverged" or "failed"; ``message`` says why, ``t_end`` where it stopped.
    stats : integrator statistics (steps, function/Jacobian evaluations, LU decompositions,
        wall time).
    meta : free-form description (model, controller, scenario) written with the file.
    """

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    z: np.ndarray
    tau: np.ndarray
    tip_pose: np.ndarray
    tip_velocity: np.ndarray
    status: str = "ok"
    message: str = ""
    t_end: float = 0.0
    stats: dict = field(default_factory=dict)
    meta: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        """True when the run reached t_final without divergence or failure."""
        return self.status == "ok"

    def save(self, path):
        """Write this result to an ``.npz`` file atomically (see :func:`flexpin.results.save_result`)."""
        from .results import save_result

        return save_result(self, path)


class _ClosedLoop:
    """f(t, x), and its Jacobian with ∂f/∂t, for an arm driven by a controller.

    Each evaluation keeps what it computed (M, q̈, τ, the measurement) for the state it was
    given; the integrator asks for the Jacobian at the state it has just evaluated (the step's
    end point), and :meth:`jacobian` then reuses those instead of recomputing them.
    """

    #: forward-difference step of ∂τ/∂t, ∂ż/∂t (relative to max(1, |t|))
    dt_rel = 1e-7

    def __init__(self, arm: FlexibleArm, controller: Controller):
        self.arm = arm
        self.ctrl = controller
        self.n = arm.nq
        self.nj = arm.n_joints
        self.nz = controller.n_states
        self.nfev = 0
        self.njev = 0
        self._plain = isinstance(controller, TorqueFunction)
        self._last = None  # (t, x, M, qdd, tau, zdot, measurement) of the last evaluation
        self._kargs = None  # (plant, K, D, law) once use_compiled() is called

    def use_compiled(self, law) -> tuple:
        """Evaluate with the compiled closed loop (:mod:`flexpin._closed_loop_kernel`) of the packed
        law; returns its kernel arguments (plant, K, D, law)."""
        self._ck = _aot.kernels("_closed_loop_kernel")
        arm = self.arm
        self._kargs = (arm._chain, np.ascontiguousarray(arm.stiffness), np.ascontiguousarray(arm.damping), law)
        return self._kargs

    def split(self, x):
        n = self.n
        return x[:n], x[n:2 * n], x[2 * n:]

    def measurement(self, q, v) -> Measurement:
        rho, rho_dot = self.arm._tip_state(q, v)
        nj = self.nj
        return Measurement(q[:nj].copy(), v[:nj].copy(), rho, rho_dot)

    def measurement_of(self, t, x) -> Measurement:
        """The measurement at state x (from the last evaluation when it was at x)."""
        c = self._last
        if c is not None and c[0] == t and np.array_equal(c[1], x):
            return c[6]
        q, v, _ = self.split(x)
        return self.measurement(q, v)

    def torque(self, t, q, v, z):
        if self._plain:
            return np.asarray(self.ctrl.fn(t, q, v), dtype=float), np.zeros(0)
        return self.ctrl.output(t, self.measurement(q, v), z)

    def _evaluate(self, t, x):
        """(M, q̈, τ, ż, y): one plant evaluation and one controller output."""
        if self._kargs is not None:
            _, M, qdd, tau, zdot, rho, rho_dot = self._ck.closed_loop_f(*self._kargs, float(t), x)
            if np.all(np.isfinite(qdd)) and np.all(np.isfinite(tau)):
                n, nj = self.n, self.nj
                y = Measurement(x[:nj].copy(), x[n:n + nj].copy(), rho, rho_dot)
                self._last = (t, x.copy(), M, qdd, tau, zdot, y)
                return M, qdd, tau, zdot, y
            # not finite: the Python path explains an Euler singularity (or returns the same NaN)
        q, v, z = self.split(x)
        M, nvec, rho, rho_dot = self.arm._state_terms(q, v)
        nj = self.nj
        y = Measurement(q[:nj].copy(), v[:nj].copy(), rho, rho_dot)
        if self._plain:
            tau, zdot = np.asarray(self.ctrl.fn(t, q, v), dtype=float), np.zeros(0)
        else:
            tau, zdot = self.ctrl.output(t, y, z)
        if tau.shape != (nj,):
            what = "torque function" if self._plain else f"controller {type(self.ctrl).__name__}"
            raise InputError(f"torque: the {what} returned an array of shape {np.shape(tau)} at t = {t:.6g} s; "
                             f"expected ({nj},), one torque per joint")
        qdd = self.arm._kernels.accel(M, nvec, tau)
        self._last = (t, x.copy(), M, qdd, tau, zdot, y)   # a copy: callers may reuse x
        return M, qdd, tau, zdot, y

    def __call__(self, t, x):
        self.nfev += 1
        _, qdd, _, zdot, _ = self._evaluate(t, x)
        n = self.n
        out = np.empty(x.size)
        out[:n] = x[n:2 * n]
        out[n:2 * n] = qdd
        out[2 * n:] = zdot
        return out

    def jacobian(self, t, x):
        """∂f/∂x: Pinocchio RNEA derivatives for the plant, chain rule through the measurement."""
        return self.jacobian_and_time_derivative(t, x)[0]

    def jacobian_and_time_derivative(self, t, x):
        """(∂f/∂x, ∂f/∂t).

        The plant is autonomous, so ∂f/∂t = col{0, M⁻¹ B ∂τ/∂t, ∂ż/∂t}: a forward difference of
        the controller alone at the fixed measurement.
        """
        self.njev += 1
        arm, n, nj = self.arm, self.n, self.nj
        q, v, z = self.split(x)
        T = arm.T
        c = self._last
        if c is not None and c[0] == t and np.array_equal(c[1], x):
            M, qdd, tau, zdot, y = c[2:]
        else:
            M, qdd, tau, zdot, y = self._evaluate(t, x)
        dt = self.dt_rel * max(1.0, abs(t))
        kern = arm._kernels
        if self._kargs is not None:
            # compiled closed loop: Pinocchio's derivative pass, then one compiled call
            return self._ck.jacobian(*self._kargs, float(t), x, M, tau, zdot, y.rho, y.rho_dot,
                                     *_fine_derivatives(arm, q, v, qdd), dt)
        # user code first (torque functions and controllers may use Pinocchio on arm.data,
        # which would overwrite the RNEA-derivative matrices Pinocchio returns by reference)
        if self._plain:
            dtq, dtv, dtz = self._fd_torque(t, q, v)
            dzq = dzv = np.zeros((0, n))
            dzz = np.zeros((0, 0))
            dtau_dt = (np.asarray(self.ctrl.fn(t + dt, q, v), dtype=float) - tau) / dt
            dzdt = np.zeros(0)
        else:
            dtau_dy, dtau_dz, dzd_dy, dzd_dz = self.ctrl.jacobian(t, y, z)
            tau1, zdot1 = self.ctrl.output(t + dt, y, z)
            dtau_dt, dzdt = (tau1 - tau) / dt, (zdot1 - zdot) / dt
        # RNEA derivatives at (q, q̇, q̈); the pass also leaves the tip-velocity derivatives
        qf, vf = T @ q, T @ v
        dtau_q, dtau_v, _ = pin.computeRNEADerivatives(arm.model, arm.data, qf, vf, T @ qdd)
        if not self._plain:
            Jtip, drho_dot_dq = arm._tip_derivatives_after_rnea(y.rho)
            # chain rule through the measurement y = col{θ, θ̇, ρ, ρ̇}
            dtq = kern._chain(dtau_dy, Jtip, drho_dot_dq, nj, True)
            dtv = kern._chain(dtau_dy, Jtip, drho_dot_dq, nj, False)
            dzq = kern._chain(dzd_dy, Jtip, drho_dot_dq, nj, True)
            dzv = kern._chain(dzd_dy, Jtip, drho_dot_dq, nj, False)
            dtz, dzz = dtau_dz, dzd_dz
        ptr, col, val = arm._T_csr
        return kern.closed_loop_jacobian(M, kern.project(dtau_q, ptr, col, val, n), kern.project(dtau_v, ptr, col, val, n),
                                         arm.stiffness, arm.damping,
                                         np.ascontiguousarray(dtq), np.ascontiguousarray(dtv),
                                         np.ascontiguousarray(dtz, dtype=float), dtau_dt,
                                         np.ascontiguousarray(dzq), np.ascontiguousarray(dzv),
                                         np.ascontiguousarray(dzz, dtype=float), dzdt)

    def _fd_torque(self, t, q, v):
        """∂τ/∂q, ∂τ/∂v of a plain torque callable by forward differences (n + n + 1 calls;
        relative error ~1e-8, ample for the Rosenbrock matrix)."""
        n, fn = self.n, self.ctrl.fn
        tau0 = np.asarray(fn(t, q, v), dtype=float)
        dq = np.empty((self.nj, n))
        dv = np.empty((self.nj, n))
        for i in range(n):
            hq = 1e-7 * max(1.0, abs(q[i]))
            e = np.zeros(n)
            e[i] = hq
            dq[:, i] = (np.asarray(fn(t, q + e, v), dtype=float) - tau0) / hq
            hv = 1e-7 * max(1.0, abs(v[i]))
            e[i] = hv
            dv[:, i] = (np.asarray(fn(t, q, v + e), dtype=float) - tau0) / hv
        return dq, dv, np.zeros((self.nj, 0))


def _pinocchio_derivatives(arm: FlexibleArm, q, v, qdd) -> tuple:
    """Pinocchio's derivative pass on the fine model at (q, q̇, q̈) and the tip-frame quantities it
    leaves: (∂RNEA/∂q_fine, ∂RNEA/∂v_fine, tip rotation, LOCAL tip twist, LOCAL tip Jacobian, its
    velocity derivatives)."""
    T = arm.T
    return _pinocchio_derivatives_fine(arm, T @ q, T @ v, T @ qdd)


def _pinocchio_derivatives_fine(arm: FlexibleArm, qf, vf, af) -> tuple:
    """:func:`_pinocchio_derivatives` at the fine model's coordinates (qf, vf, af) = T (q, q̇, q̈)."""
    m, d, ee = arm.model, arm.data, arm.ee_id
    dtau_q, dtau_v, _ = pin.computeRNEADerivatives(m, d, qf, vf, af)
    Mt = pin.updateFramePlacement(m, d, ee)
    nu = pin.getFrameVelocity(m, d, ee, pin.LOCAL).vector
    dnu_dq, _ = pin.getFrameVelocityDerivatives(m, d, ee, pin.LOCAL)
    Jb = pin.getFrameJacobian(m, d, ee, pin.LOCAL)
    return dtau_q, dtau_v, Mt.rotation, nu, Jb, dnu_dq


class _DerivativeIO:
    """What a running compiled integration shares with its derivative pass: the arm, the arrays
    of :func:`flexpin._closed_loop_kernel.integrate`'s ``io`` and the exception of a failed pass."""

    def __init__(self, arm: FlexibleArm, x0, qdd0):
        nf = arm.T.shape[0]
        n = arm.nq
        fine_in = np.empty((3, nf))
        fine_in[0], fine_in[1], fine_in[2] = arm.T @ x0[:n], arm.T @ x0[n:2 * n], arm.T @ qdd0
        out = _pinocchio_derivatives_fine(arm, fine_in[0], fine_in[1], fine_in[2])   # (the shapes)
        self.arm = arm
        # ∂RNEA/∂q and ∂RNEA/∂q̇ are views of arm.data's own matrices, which every pass rewrites in
        # place: shared as they are (no 2 × 114² copy per step) when they are plain C arrays
        dq, dv = out[0], out[1]
        self.shared = None
        if all(type(a) is np.ndarray and a.dtype == np.float64 and a.flags.c_contiguous and a.flags.writeable
               and a.flags.aligned for a in (dq, dv)):
            self.shared = (dq.ctypes.data, dv.ctypes.data)
        copies = [np.ascontiguousarray(a, dtype=np.float64).copy() for a in out]
        if self.shared is not None:
            copies[0], copies[1] = dq, dv
        self.io = (fine_in, *copies, np.zeros(1, dtype=np.int64))
        self.error: BaseException | None = None


#: handle → the :class:`_DerivativeIO` of a running compiled integration
_DERIVATIVE_PASSES: dict = {}


def _derivative_pass(handle: int) -> int:
    """Pinocchio's derivative pass for the compiled integration registered under ``handle``,
    called from the kernel through :data:`DERIVATIVE_CALLBACK`: reads T (q, q̇, q̈) from the rows
    of ``io[0]``, writes (∂RNEA/∂q_fine, ∂RNEA/∂v_fine, tip rotation, LOCAL tip twist, LOCAL tip
    Jacobian, its velocity derivatives) into ``io[1:7]`` and then 1 into ``io[7]``.  Ordinary
    Python (signal handlers run here); an exception is kept for the caller, which re-raises it."""
    ent = _DERIVATIVE_PASSES[handle]
    try:
        io = ent.io
        fine_in = io[0]
        res = _pinocchio_derivatives_fine(ent.arm, fine_in[0], fine_in[1], fine_in[2])
        first = 1
        if ent.shared is not None:   # (written in place by Pinocchio: io[1], io[2] are these matrices)
            if (res[0].ctypes.data, res[1].ctypes.data) != ent.shared:
                raise RuntimeError("flexpin: Pinocchio moved its RNEA-derivative matrices during a compiled "
                                   "integration (another pass on the arm's data?)")
            first = 3
        for dst, src in zip(io[first:7], res[first - 1:]):
            dst[...] = src
        io[7][0] = 1
    except BaseException as exc:   # (KeyboardInterrupt, RunInterrupted included: re-raised by the caller)
        ent.error = exc
    return 0


#: the C entry (``int64 f(int64 handle)``) of :func:`_derivative_pass`, called by the kernel
DERIVATIVE_CALLBACK = ctypes.CFUNCTYPE(ctypes.c_int64, ctypes.c_int64)(_derivative_pass)
_CALLBACK_ADDRESS = ctypes.cast(DERIVATIVE_CALLBACK, ctypes.c_void_p).value


def _escaped_from_callback(u) -> bool:
    """Whether an unraisable-exception report is of :func:`_derivative_pass` (ctypes names the
    function in ``object`` up to Python 3.12, in the message from 3.13: the traceback decides)."""
    if u.object is _derivative_pass:
        return True
    tb = getattr(u, "exc_traceback", None)
    while tb is not None:
        if tb.tb_frame.f_code is _derivative_pass.__code__:
            return True
        tb = tb.tb_next
    return False


_HOOK_LOCK = threading.Lock()
_HOOK_STATE = {"users": 0, "previous": None}
_ACTIVE = threading.local()   # .ent: the _DerivativeIO of the run in this thread


def _unraisable_hook(u) -> None:
    ent = getattr(_ACTIVE, "ent", None)
    if ent is not None and _escaped_from_callback(u):
        if ent.error is None:
            ent.error = u.exc_value
        return
    (_HOOK_STATE["previous"] or sys.__unraisablehook__)(u)


class _CallbackErrors:
    """Keeps an exception that escaped :func:`_derivative_pass` before its ``try`` (a signal
    handler can raise on the function's first instruction): ctypes reports such an exception to
    :func:`sys.unraisablehook` and returns to the kernel, which sees ``done`` unset.  The hook is
    installed while any run is active (runs in several threads each get their own exception);
    other reports go to the hook that was there before."""

    def __init__(self, ent: _DerivativeIO):
        self.ent = ent

    def __enter__(self):
        with _HOOK_LOCK:
            if _HOOK_STATE["users"] == 0:
                _HOOK_STATE["previous"] = sys.unraisablehook
                sys.unraisablehook = _unraisable_hook
            _HOOK_STATE["users"] += 1
        self.outer = getattr(_ACTIVE, "ent", None)
        _ACTIVE.ent = self.ent
        return self

    def __exit__(self, *exc):
        _ACTIVE.ent = self.outer
        with _HOOK_LOCK:
            _HOOK_STATE["users"] -= 1
            if _HOOK_STATE["users"] == 0:
                if sys.unraisablehook is _unraisable_hook:
                    sys.unraisablehook = _HOOK_STATE["previous"]
                _HOOK_STATE["previous"] = None
        return False


def _fine_derivatives(arm: FlexibleArm, q, v, qdd) -> tuple:
    """:func:`_pinocchio_derivatives` as the compiled Jacobian takes them: (∂RNEA/∂q_fine,
    ∂RNEA/∂v_fine, T by rows, tip rotation, LOCAL tip twist, LOCAL tip Jacobian, its velocity
    derivatives)."""
    dtau_q, dtau_v, R, nu, Jb, dnu_dq = _pinocchio_derivatives(arm, q, v, qdd)
    return dtau_q, dtau_v, arm._T_csr, R, nu, Jb, dnu_dq


def _euler_singularity(loop: _ClosedLoop, t: float, y) -> str | None:
    """The Python path's explanation when a compiled run failed (step size collapsed) at the 3-2-1
    Euler singularity: the compiled evaluations mark such a stage NaN and reject the step, where
    the Python path raises :class:`~flexpin.errors.SingularityError`.  Checks the measured tip
    at y, and for a μ-tip law its desired path at t, against 10× the singularity threshold; None
    if neither is there."""
    from .kinematics import EULER_SINGULAR_COS

    try:
        loop._evaluate(t, y)        # raises at the singularity itself (tip or desired path)
    except SingularityError as exc:
        return str(exc)
    arm = loop.arm
    R = arm.tip_placement(y[:arm.nq]).rotation
    if np.hypot(R[0, 0], R[1, 0]) < 10 * EULER_SINGULAR_COS:
        return ("tip orientation is at the 3-2-1 Euler singularity |psi2| = pi/2 (psi1 and psi3 undefined): "
                "choose a trajectory that keeps |psi2| < pi/2")
    trajectory = getattr(loop.ctrl, "trajectory", None)
    if trajectory is not None and loop._kargs[3].kind == _ck_kind("MU_TIP"):   # (the laws that use ρ_d)
        try:
            psi2 = float(trajectory(float(t)).rho[4])
        except SingularityError as exc:
            return str(exc)
        if abs(np.cos(psi2)) < 10 * EULER_SINGULAR_COS:
            return (f"the desired path reaches the 3-2-1 Euler singularity |psi2| = pi/2 (psi2 = {psi2:.6g} rad), "
                    "where S(psi) and P_t are not invertible: keep |psi2| < pi/2")
    return None


def _integrate_compiled(loop: _ClosedLoop, x0, t_out, t_final, rtol, atol, max_step, tab, elastic_bound, progress):
    """The integration loop of :func:`simulate` for a compiled law.

    The steps run in :func:`flexpin._closed_loop_kernel.integrate`: per step, Pinocchio's
    derivative pass at the current state (:func:`_derivative_pass`, called back through a C
    function pointer), then
    :func:`~flexpin._closed_loop_kernel.advance` (Jacobian, attempts with step-size control,
    end-point evaluation, divergence checks, dense output).  The same steps and arithmetic as the
    Python loop with :class:`~flexpin.integrators.Rosenbrock`, without its per-step Python work.
    Python takes over for ``progress`` (every t_final/100 of simulated time) and for the
    explanation of a stop: an accepted state at the Euler singularity is re-evaluated on the
    Python path, which raises the explained :class:`~flexpin.errors.SingularityError`; a run whose
    step size collapsed there is reported as failed with that explanation.

    Returns (samples X, status, message, last good time, counters).
    """
    ck, kargs, arm, ctrl = loop._ck, loop._kargs, loop.arm, loop.ctrl
    law = kargs[3]
    n, nj = arm.nq, arm.n_joints
    c = np.ascontiguousarray
    tab_args = (tab.gamma, c(tab.alpha, dtype=float), c(tab.gamma_i, dtype=float), c(tab.A, dtype=float),
                c(tab.C, dtype=float), c(tab.M, dtype=float), c(tab.E, dtype=float),
                c(tab.H if tab.H is not None else np.zeros((0, tab.M.size)), dtype=float),
                np.array(tab.new_f, dtype=np.bool_), float(tab.order),
                Rosenbrock.safety, Rosenbrock.fac_min, Rosenbrock.fac_max, float(max_step), float(t_final), float(rtol),
                np.broadcast_to(np.asarray(atol, dtype=float), x0.shape).copy())
    tip_checks = law.kind == ck.MU_TIP
    if tip_checks:
        b = ctrl.bounds
        bounds = np.array([b.position_error, b.attitude_error, b.estimate_factor], dtype=float)
        est_scale = c(ctrl._est_scale, dtype=float)
    else:
        bounds, est_scale = np.zeros(3), np.ones(1)
    X = np.empty((len(t_out), x0.size))
    X[0] = x0
    t, y = 0.0, x0.copy()
    end = ck.closed_loop_f(*kargs, 0.0, y)
    if not (np.all(np.isfinite(end[2])) and np.all(np.isfinite(end[3]))):
        loop._evaluate(0.0, y)   # the Python path explains an Euler singularity
    h = 1e-4 * max(1.0, abs(t_final))    # Rosenbrock's default first step
    k, t_good, status, message = 1, 0.0, "ok", ""
    counts = np.zeros(5, dtype=np.int64)    # steps, f-evaluations, Jacobians, LUs, rejected attempts
    counts[1] = 1
    chunk = t_final / 100 if progress is not None else np.inf   # (a return to Python costs ~0.1 ms)
    handle = id(loop)
    ent = _DERIVATIVE_PASSES[handle] = _DerivativeIO(arm, y, end[2])
    run = None
    gc_was = gc.isenabled()
    try:
        with _CallbackErrors(ent):
            while True:
                args = (*kargs, *tab_args, arm._T_csr, t, y, end, h, t_out, k, X, elastic_bound, tip_checks,
                        bounds, est_scale, _CALLBACK_ADDRESS, handle, ent.io, t + chunk, _ClosedLoop.dt_rel, counts)
                if run is None:   # (the same types at every call: the kernel's outputs come back in)
                    run = _aot.bound(ck.integrate, *args)
                gc.disable()   # (during the steps only: they make no cycles; collections were 2–3 % of a PD run)
                try:
                    code, t, y, end, h, k, t_good = run(*args)
                finally:
                    if gc_was:
                        gc.enable()
                if code == ck.CALLBACK:
                    raise ent.error if ent.error is not None else RuntimeError(
                        "flexpin: the derivative pass of the compiled integration failed without an exception")
                if code == ck.EULER:
                    loop._evaluate(t, y)   # the Python path explains an Euler singularity
                elif code != ck.RUNNING:
                    break
                if progress is not None:
                    progress(t)
    finally:
        del _DERIVATIVE_PASSES[handle]
    euler = _euler_singularity(loop, t, y) if code in (ck.SINGULAR, ck.UNDERFLOW) else None
    if euler is not None:   # the stages crossed it (NaN, rejected) until h collapsed: say why
        status, message = "failed", f"integrator failed at t = {t:.6g} s: {euler}"
    elif code == ck.SINGULAR:
        status, message = "failed", (f"integrator failed at t = {t:.6g} s: Rosenbrock matrix 1/(h gamma) - J "
                                     f"is singular (h = {h:.3g} s)")
    elif code == ck.UNDERFLOW:
        status, message = "failed", (f"integrator failed at t = {t:.6g} s: step size underflow at "
                                     f"t = {t:.6g} s (h = {h:.3g} s)")
    elif code in (ck.NOT_FINITE, ck.ELASTIC, ck.TIP_OR_ESTIMATE):
        if code == ck.NOT_FINITE:
            why = "state became NaN/inf"
        elif code == ck.ELASTIC:
            why = f"elastic coordinate exceeded {elastic_bound:.3g} m"
        else:   # the controller words it (the same bounds, checked in numpy)
            y_meas = Measurement(y[:nj].copy(), y[n:n + nj].copy(), end[5], end[6])
            why = ctrl.diverged(t, y_meas, y[2 * n:]) or "tip error or estimate bound exceeded"
        status, message = "diverged", f"diverged at t = {t:.4g} s: {why}"
    elif progress is not None:
        progress(t)
    cnt = dict(zip(("n_steps", "nfev", "njev", "nlu", "n_rejected"), (int(i) for i in counts)))
    loop.nfev, loop.njev = cnt["nfev"], cnt["njev"]
    return X[:k], status, message, t_good, cnt


def _ck_kind(name: str) -> int:
    from . import _closed_loop_kernel

    return getattr(_closed_loop_kernel, name)


def _as_controller(torque) -> Controller:
    if isinstance(torque, Controller):
        return torque
    if callable(torque):
        return TorqueFunction(torque)
    raise InputError("torque: expected a callable torque(t, q, v) -> tau or a flexpin Controller")


def simulate(arm: FlexibleArm, torque, t_final: float, q0=None, v0=None, dt_out: float = 0.01,
             rtol: float = 1e-6, atol: float | None = None, max_step: float = np.inf,
             elastic_bound: float | None = None, progress=None, meta: dict | None = None,
             method: str = "rodas4", compiled: bool = True) -> Result:
    """Integrate the truth model under a torque law.

    Parameters
    ----------
    arm : FlexibleArm
        The truth model.
    torque : callable or Controller
        ``torque(t, q, v) -> τ`` (sees the full state), or a :class:`~flexpin.interfaces.Controller`
        (sees only the :class:`~flexpin.interfaces.Measurement`).
    t_final : float
        End time (s).
    q0, v0 : array_like, optional
        Initial coordinates and velocities (zero by default).
    dt_out : float
        Spacing of the output samples (s); the integrator chooses its own steps.
    rtol, atol : float
        Integrator tolerances; ``atol`` defaults to ``rtol`` × a per-state scale
        (1 m or rad for coordinates, 1 m/s or rad/s for velocities, max(1, |z(0)|) for controller
        states: an absolute error of rtol in those units; the 1e-3 scale used before forced the
        integrator to resolve sub-nanometre ripples of the undamped stretch modes — 3.4x more steps
        for RMS tip errors that agree to 1.4e-6 relative, measured on the fixed-parameter run).
    max_step : float
        Largest step the integrator may take (s).
    elastic_bound : float, optional
        |q_e| above which the run is declared diverged (default: 0.25 × shortest beam length).
    progress : callable, optional
        ``progress(t)`` called as the run advances (e.g. a tqdm update): after every accepted
        step, or on the compiled path after the first step past every t_final/100 of simulated
        time and at the end.
    meta : dict, optional
        Stored in :attr:`Result.meta`.
    method : {"rodas4", "rodas5p", "ros4", "radau"}
        Integrator: RODAS4 (default; :mod:`flexpin.integrators`, linearly implicit, one exact
        Jacobian and LU per step), the Rosenbrock alternatives Rodas5P and ROS4 (measured slower
        on the paper's runs), or scipy's Radau IIA (simplified Newton).
    compiled : bool
        True (default): with a Rosenbrock method, a built-in law (PD, fixed, adaptive — eq. 30 as
        printed too —, :class:`~flexpin.JointPDController` on the cycloidal path, and the
        true-Jacobian diagnostic of :mod:`flexpin.experiment`) and a serial-chain arm, the step
        loop runs compiled (:mod:`flexpin._closed_loop_kernel`, the same arithmetic as the Python
        path); False forces the Python evaluation path.

    Returns
    -------
    Result
        With ``status`` "ok", or "diverged"/"failed" and the data up to the last good time.
    """
    t_final = positive(t_final, "t_final")
    dt_out = positive(dt_out, "dt_out")
    n = arm.nq
    q0 = np.zeros(n) if q0 is None else vector(q0, n, "q0")
    v0 = np.zeros(n) if v0 is None else vector(v0, n, "v0")
    ctrl = _as_controller(torque)
    loop = _ClosedLoop(arm, ctrl)
    z0 = np.asarray(ctrl.initial_state(), dtype=float)
    x0 = np.concatenate([q0, v0, z0])
    if elastic_bound is None:
        elastic_bound = 0.25 * min([lk.beam.length for lk in arm.links], default=1.0)
    if atol is None:
        scale = np.concatenate([np.full(2 * n, 1.0), np.maximum(1.0, np.abs(z0))])
        atol = rtol * scale
    t_out = np.arange(0.0, t_final + 0.5 * dt_out, dt_out)
    t_out = t_out[t_out <= t_final + 1e-12]
    xs = [x0]
    status, message = "ok", ""
    wall0 = time.perf_counter()
    tableaus = {"rodas4": RODAS4, "rodas5p": RODAS5P, "ros4": ROS4}
    law = ctrl._law_data() if compiled and method in tableaus and arm._chain is not None else None
    if law is not None and law.fcd is not arm._chain and law.kind == _ck_kind("TRUE_JACOBIAN"):
        law = None   # a truth-side law packed for another arm: the Python path (and its shape checks)
    if law is not None:
        loop.use_compiled(law)
    if law is not None:
        X, status, message, t_good, counts = _integrate_compiled(loop, x0, t_out, t_final, rtol, atol, max_step,
                                                             tableaus[method], elastic_bound, progress)
        xs = list(X)
    elif method in tableaus:
        solver = Rosenbrock(loop, loop.jacobian_and_time_derivative, 0.0, x0, t_final, rtol=rtol, atol=atol,
                            max_step=max_step, jac_gives_dfdt=True,
                            tableau=tableaus[method])
        dense_of = lambda s: s.dense  # noqa: E731
    elif method == "radau":
        from scipy.integrate import Radau   # (imported here: scipy.integrate costs 0.4 s to import)

        solver = Radau(loop, 0.0, x0, t_final, rtol=rtol, atol=atol, jac=loop.jacobian, max_step=max_step)
        dense_of = lambda s: s.dense_output()  # noqa: E731
    else:
        raise InputError(f"method: must be one of {sorted(tableaus) + ['radau']}, got {method!r}")
    k = 1
    n_steps = 0
    if law is None:
        t_good = 0.0
    while law is None and k < len(t_out):
        try:
            msg = solver.step()
        except (np.linalg.LinAlgError, FloatingPointError, ValueError) as exc:
            status, message = "failed", f"integrator failed at t = {solver.t:.6g} s: {exc}"
            break
        if solver.status == "failed":
            status, message = "failed", f"integrator failed at t = {solver.t:.6g} s: {msg}"
            break
        n_steps += 1
        x = solver.y
        q, v, z = loop.split(x)
        why = None
        if not np.all(np.isfinite(x)):
            why = "state became NaN/inf"
        elif arm.n_modes and np.abs(q[arm.n_joints:]).max() > elastic_bound:
            why = f"elastic coordinate exceeded {elastic_bound:.3g} m"
        elif not isinstance(ctrl, TorqueFunction):
            why = ctrl.diverged(solver.t, loop.measurement_of(solver.t, x), z)
        if why is not None:
            # keep the data up to the last good step: the diverged step contributes no samples
            status, message = "diverged", f"diverged at t = {solver.t:.4g} s: {why}"
            break
        dense = dense_of(solver)
        while k < len(t_out) and t_out[k] <= solver.t + 1e-12:
            xs.append(dense(t_out[k]))
            k += 1
        t_good = solver.t
        if progress is not None:
            progress(solver.t)
        if solver.status == "finished":
            break
    wall = time.perf_counter() - wall0
    X = np.array(xs)
    T = t_out[: len(X)]
    Q, V, Z = X[:, :n], X[:, n:2 * n], X[:, 2 * n:]
    taus, rhos, rhods = [], [], []
    if law is not None:   # compiled, one call; rows that are not finite are redone below (explained)
        st, sr, srd = loop._ck.sample_outputs(*loop._kargs, np.ascontiguousarray(T), np.ascontiguousarray(X))
        good = np.isfinite(st).all(axis=1) & np.isfinite(sr).all(axis=1)
    for i, (ti, qi, vi, zi) in enumerate(zip(T, Q, V, Z)):
        if law is not None and good[i]:
            taus.append(st[i])
            rhos.append(sr[i])
            rhods.append(srd[i])
            continue
        y = loop.measurement(qi, vi)
        taus.append(np.asarray(ctrl.fn(ti, qi, vi), dtype=float) if loop._plain else ctrl.output(ti, y, zi)[0])
        rhos.append(y.rho)
        rhods.append(y.rho_dot)
    rosenbrock = method in tableaus
    if law is not None:
        stats = dict(method=method, rtol=rtol, n_steps=counts["n_steps"], nfev=counts["nfev"], njev=counts["njev"],
                     nlu=counts["nlu"], wall_s=wall, compiled=True, n_rejected=counts["n_rejected"])
    else:
        nlu = solver.stats.nlu if rosenbrock else int(getattr(solver, "nlu", 0))
        stats = dict(method=method, rtol=rtol, n_steps=n_steps, nfev=loop.nfev, njev=loop.njev, nlu=nlu,
                     wall_s=wall, compiled=law is not None)
        if rosenbrock:
            stats["n_rejected"] = solver.stats.n_rejected
    return Result(T, Q, V, Z, np.array(taus).reshape(len(T), arm.n_joints), np.array(rhos).reshape(len(T), 6),
                  np.array(rhods).reshape(len(T), 6), status, message,
                  float(T[-1]) if status == "ok" else float(t_good), stats, dict(meta or {}))
