"""The compiled integration of a built-in law: Pinocchio's derivative pass called back from the
kernel's step loop (:func:`flexpin._kernels.rosenbrock.integrate`), and the loop around it.
"""

from __future__ import annotations

import ctypes
import gc
import sys
import threading

import numpy as np

from .._kernels.layouts import MU_TIP
from ..control.base import Controller, Measurement
from ..errors import FlexpinError, InputError
from ..model.arm import FlexibleArm
from .closed_loop import _ClosedLoop
from .derivatives import _pinocchio_derivatives_fine
from .integrators import STALL_NEAR_EULER, Rosenbrock, StepControl, stall_message
from .python_law import PythonLaw, _law_pass


class _DerivativeIO:
    """What a running compiled integration shares with its derivative pass: the arm, the arrays
    of :func:`flexpin._kernels.rosenbrock.integrate`'s ``io`` and the exception of a failed pass."""

    def __init__(self, arm: FlexibleArm, x0, qdd0):
        nf = arm.T.shape[0]
        n = arm.nq
        fine_in = np.empty((3, nf))
        fine_in[0], fine_in[1], fine_in[2] = arm.T @ x0[:n], arm.T @ x0[n : 2 * n], arm.T @ qdd0
        out = _pinocchio_derivatives_fine(arm, fine_in[0], fine_in[1], fine_in[2])  # (the shapes)
        self.arm = arm
        # ∂RNEA/∂q and ∂RNEA/∂q̇ are views of arm.data's own matrices, which every pass rewrites in
        # place: shared as they are (no 2 × 114² copy per step) when they are plain C arrays
        dq, dv = out[0], out[1]
        self.shared = None
        if all(
            type(a) is np.ndarray
            and a.dtype == np.float64
            and a.flags.c_contiguous
            and a.flags.writeable
            and a.flags.aligned
            for a in (dq, dv)
        ):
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
        if ent.shared is not None:  # (written in place by Pinocchio: io[1], io[2] are these matrices)
            if (res[0].ctypes.data, res[1].ctypes.data) != ent.shared:
                raise RuntimeError(
                    "flexpin: Pinocchio moved its RNEA-derivative matrices during a compiled "
                    "integration (another pass on the arm's data?)"
                )
            first = 3
        for dst, src in zip(io[first:7], res[first - 1 :]):
            dst[...] = src
        io[7][0] = 1
    except BaseException as exc:  # (KeyboardInterrupt, RunInterrupted included: re-raised by the caller)
        ent.error = exc
    return 0


#: the C entry (``int64 f(int64 handle)``) of :func:`_derivative_pass`, called by the kernel
DERIVATIVE_CALLBACK = ctypes.CFUNCTYPE(ctypes.c_int64, ctypes.c_int64)(_derivative_pass)
_CALLBACK_ADDRESS = ctypes.cast(DERIVATIVE_CALLBACK, ctypes.c_void_p).value


def _escaped_from_callback(u) -> bool:
    """Whether an unraisable-exception report is of :func:`_derivative_pass` (ctypes names the
    function in ``object`` up to Python 3.12, in the message from 3.13: the traceback decides)."""
    if u.object is _derivative_pass or u.object is _law_pass:
        return True
    tb = getattr(u, "exc_traceback", None)
    while tb is not None:
        if tb.tb_frame.f_code in (_derivative_pass.__code__, _law_pass.__code__):
            return True
        tb = tb.tb_next
    return False


_HOOK_LOCK = threading.Lock()
_HOOK_STATE = {"users": 0, "previous": None}
_ACTIVE = threading.local()  # .ent: the _DerivativeIO of the run in this thread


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


def _integrate_compiled(
    loop: _ClosedLoop,
    kargs: tuple,
    python_law: PythonLaw | None,
    x0,
    t_out,
    t_final,
    ctl: StepControl,
    elastic_bound,
    progress,
):
    """The integration loop of :func:`simulate` on the compiled plant: a built-in law packed for
    the kernels, or a Python law (``python_law``) they call back.  ``kargs`` = (plant, K, D, law);
    ``ctl``: the method, tolerances, largest step and error filter.

    The steps run in :func:`flexpin._kernels.rosenbrock.integrate`: per step, Pinocchio's
    derivative pass at the current state (:func:`_derivative_pass`, called back through a C
    function pointer), then
    :func:`~flexpin._kernels.rosenbrock._advance` (Jacobian, attempts with step-size control,
    end-point evaluation, divergence checks, dense output).  The same steps and arithmetic as the
    Python loop with :class:`~flexpin.sim.integrators.Rosenbrock`, without its per-step Python work.
    Python takes over for ``progress`` (every t_final/100 of simulated time) and for the
    explanation of a stop: an accepted state at the Euler singularity is re-evaluated on the
    Python path, which raises the explained :class:`~flexpin.errors.SingularityError`; a run whose
    step size collapsed there is reported as failed with that explanation.

    A Python law's :class:`~flexpin.errors.FlexpinError` ends the run as failed with its message;
    its other exceptions (and :class:`~flexpin.errors.InputError`) propagate.

    Returns (samples X, status, message, last good time, counters).
    """
    from .._kernels import closed_loop as cl  # (deferred for start-up time: numba's import costs ~0.3 s)
    from .._kernels import rosenbrock as ck

    if python_law is not None:
        with python_law:
            try:
                return _integrate(
                    loop,
                    kargs,
                    python_law,
                    x0,
                    t_out,
                    t_final,
                    ctl,
                    elastic_bound,
                    progress,
                    cl,
                    ck,
                )
            except FlexpinError as exc:
                if isinstance(exc, InputError) or python_law.partial is None:
                    raise
                X, t_good, cnt = python_law.partial
                python_law.raised = True  # (its message says why: no note of a non-finite output)
                return X, "failed", f"integrator failed at t = {t_good:.6g} s: {exc}", t_good, cnt
    return _integrate(loop, kargs, None, x0, t_out, t_final, ctl, elastic_bound, progress, cl, ck)


def step_constants(ctrl: Controller, law, ctl: StepControl, t_final: float, x0) -> tuple:
    """What :func:`~flexpin._kernels.rosenbrock.integrate` takes besides the state, the same at every
    call of a run: (the tableau and step control's arguments, tip_checks, bounds, est_scale).

    Parameters
    ----------
    ctrl : Controller
    law : LawData
        ``ctrl``'s packed law.
    ctl : StepControl
    t_final : float
    x0 : ndarray
        The initial state (its size sets atol's).

    Returns
    -------
    tuple
    """
    c = np.ascontiguousarray
    tab = ctl.tableau
    tab_args = (
        tab.gamma,
        c(tab.alpha, dtype=float),
        c(tab.gamma_i, dtype=float),
        c(tab.A, dtype=float),
        c(tab.C, dtype=float),
        c(tab.M, dtype=float),
        c(tab.E, dtype=float),
        c(tab.H if tab.H is not None else np.zeros((0, tab.M.size)), dtype=float),
        np.array(tab.new_f, dtype=np.bool_),
        float(tab.order),
        Rosenbrock.safety,
        Rosenbrock.fac_min,
        Rosenbrock.fac_max,
        float(ctl.max_step),
        float(t_final),
        float(ctl.rtol),
        np.broadcast_to(np.asarray(ctl.atol, dtype=float), x0.shape).copy(),
        bool(ctl.filter_error),
    )
    tip_checks = law.kind == MU_TIP
    if tip_checks:
        b = ctrl.bounds
        bounds = np.array([b.position_error, b.attitude_error, b.estimate_factor], dtype=float)
        est_scale = c(ctrl._est_scale, dtype=float)
    else:
        bounds, est_scale = np.zeros(3), np.ones(1)
    return tab_args, tip_checks, bounds, est_scale


def integrate_arguments(kargs, consts, T_csr, t, y, end, h, t_out, k, X, elastic_bound, handle, io, t_yield, counts):
    """The arguments of :func:`~flexpin._kernels.rosenbrock.integrate`, in its order: ``kargs`` =
    (plant, K, D, law), ``consts`` of :func:`step_constants`, the state (t, y, end, h, k) and the
    output and callback arrays (see the kernel)."""
    tab_args, tip_checks, bounds, est_scale = consts
    return (
        *kargs,
        *tab_args,
        T_csr,
        t,
        y,
        end,
        h,
        t_out,
        k,
        X,
        elastic_bound,
        tip_checks,
        bounds,
        est_scale,
        _CALLBACK_ADDRESS,
        handle,
        io,
        t_yield,
        _ClosedLoop.dt_rel,
        counts,
    )


def _integrate(loop, kargs, python_law, x0, t_out, t_final, ctl, elastic_bound, progress, cl, ck):
    """:func:`_integrate_compiled`'s loop (``python_law`` registered for its callback)."""
    arm, ctrl = loop.arm, loop.ctrl
    law = kargs[3]
    n, nj = arm.nq, arm.n_joints
    consts = step_constants(ctrl, law, ctl, t_final, x0)
    X = np.empty((len(t_out), x0.size))
    X[0] = x0
    t, y = 0.0, x0.copy()
    if python_law is not None and python_law.sampled is not None:  # a digital law's first sample
        python_law.partial = (X[:1], 0.0, dict(n_steps=0, nfev=0, njev=0, nlu=0, n_rejected=0))
        python_law.hold(0.0, loop.measurement(y[:n].copy(), y[n : 2 * n].copy()))
        if python_law.sampled.diverged_message is not None:
            why = python_law.sampled.diverged_message
            return X[:1], "diverged", f"diverged at t = 0 s: {why}", 0.0, python_law.partial[2]
    end = cl.closed_loop_f(*kargs, 0.0, y)
    if python_law is not None and python_law.error is not None:
        python_law.partial = (X[:1], 0.0, dict(n_steps=0, nfev=1, njev=0, nlu=0, n_rejected=0))
        raise python_law.error
    if python_law is not None:
        python_law.partial = None  # (set again only where the law itself stops the run)
    if not (np.all(np.isfinite(end[2])) and np.all(np.isfinite(end[3]))):
        why = loop.euler_explanation(0.0, y) or "the closed loop is not finite at the initial state"
        return (
            X[:1],
            "failed",
            f"integrator failed at t = 0 s: {why}",
            0.0,
            dict(n_steps=0, nfev=1, njev=0, nlu=0, n_rejected=0),
        )
    h = 1e-4 * max(1.0, abs(t_final))  # Rosenbrock's default first step
    k, t_good, status, message = 1, 0.0, "ok", ""
    counts = np.zeros(5, dtype=np.int64)  # steps, f-evaluations, Jacobians, LUs, rejected attempts
    counts[1] = 1
    chunk = t_final / 100 if progress is not None else np.inf  # (a return to Python costs ~0.1 ms)
    handle = id(loop)
    ent = _DERIVATIVE_PASSES[handle] = _DerivativeIO(arm, y, end[2])
    gc_was = gc.isenabled()
    try:
        with _CallbackErrors(ent):
            while True:
                args = integrate_arguments(
                    kargs,
                    consts,
                    arm._T_csr,
                    t,
                    y,
                    end,
                    h,
                    t_out,
                    k,
                    X,
                    elastic_bound,
                    handle,
                    ent.io,
                    t + chunk,
                    counts,
                )
                gc.disable()  # (during the steps only: they make no cycles; collections were 2–3 % of a PD run)
                try:
                    code, t, y, end, h, k, t_good = ck.integrate(*args)
                finally:
                    if gc_was:
                        gc.enable()
                if code == ck.CALLBACK:
                    error = ent.error
                    if python_law is not None:
                        error = python_law.error or error
                        cnt = dict(zip(("n_steps", "nfev", "njev", "nlu", "n_rejected"), (int(i) for i in counts)))
                        python_law.partial = (X[:k], t_good, cnt)  # (a flexpin error of the law: a failed run)
                    raise (
                        error
                        if error is not None
                        else RuntimeError("flexpin: a callback of the compiled integration failed without an exception")
                    )
                if code != ck.RUNNING:
                    break
                if progress is not None:
                    progress(t)
    finally:
        del _DERIVATIVE_PASSES[handle]
    near = STALL_NEAR_EULER if code in (ck.UNDERFLOW, ck.STALLED) else None
    euler = loop.euler_explanation(t, y, near) if code in (ck.SINGULAR, ck.UNDERFLOW, ck.STALLED, ck.EULER) else None
    if euler is not None:  # the stages crossed it (NaN, rejected) until h collapsed: say why
        status, message = "failed", f"integrator failed at t = {t:.6g} s: {euler}"
    elif code == ck.SINGULAR:
        status, message = (
            "failed",
            (f"integrator failed at t = {t:.6g} s: Rosenbrock matrix 1/(h gamma) - J is singular (h = {h:.3g} s)"),
        )
    elif code == ck.UNDERFLOW:
        status, message = (
            "failed",
            (f"integrator failed at t = {t:.6g} s: step size underflow at t = {t:.6g} s (h = {h:.3g} s)"),
        )
    elif code == ck.STALLED:
        status, message = "failed", (f"integrator failed at t = {t:.6g} s: {stall_message(h, t_final)}")
    elif code == ck.EULER:
        status, message = (
            "failed",
            (
                f"integrator failed at t = {t:.6g} s: the closed loop is not finite there "
                f"(torque or acceleration NaN/inf)"
            ),
        )
    elif code in (ck.NOT_FINITE, ck.ELASTIC, ck.TIP_OR_ESTIMATE):
        if code == ck.NOT_FINITE:
            why = "state became NaN/inf"
        elif code == ck.ELASTIC:
            why = f"elastic coordinate exceeded {elastic_bound:.3g} m"
        elif python_law is not None and python_law.sampled is not None:
            why = python_law.sampled.diverged_message or "the digital law diverged"
        else:  # the controller words it (the same bounds, checked in numpy)
            y_meas = Measurement(y[:nj].copy(), y[n : n + nj].copy(), end[5], end[6])
            why = ctrl.diverged(t, y_meas, y[2 * n :]) or "tip error or estimate bound exceeded"
        status, message = "diverged", f"diverged at t = {t:.4g} s: {why}"
    elif progress is not None:
        progress(t)
    cnt = dict(zip(("n_steps", "nfev", "njev", "nlu", "n_rejected"), (int(i) for i in counts)))
    loop.nfev, loop.njev = cnt["nfev"], cnt["njev"]
    return X[:k], status, message, t_good, cnt
