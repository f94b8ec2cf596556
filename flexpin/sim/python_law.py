"""A law written in Python on the compiled path: the kernels call it back once per evaluation.

A plain torque function ``torque(t, q, v)`` or a :class:`~flexpin.control.Controller` subclass
has no packed form the kernels could evaluate themselves.  :func:`pack_python_law` packs it as a
law of kind PY_STATE (a torque function) or PY_MEASURED (a controller) whose arithmetic is a C
callback into this module (:func:`_law_pass`, through ctypes): the kernels write the state into
the law's ``cb_in`` array, call back, and read τ and ż (or the law's Jacobian) from ``cb_out``
and ``cb_jac``.  Everything else of a step — the plant, its Jacobian, the Rosenbrock stages, the
step-size control, the dense output — stays compiled, so per step the only Python left is the
user's function: once per stage, and what its Jacobian needs (its own ``jacobian``, or finite
differences: 2 n + 1 calls of a torque function, 2 n_joints + 12 + n_z + 2 of a controller's
default :meth:`~flexpin.control.Controller.jacobian`).
"""

from __future__ import annotations

import ctypes

import numpy as np

from .._kernels.layouts import (
    CB_ADDRESS,
    CB_CHECKS,
    CB_DIVERGED,
    CB_DONE,
    CB_FAILED,
    CB_HANDLE,
    CB_MODE,
    CB_OUTPUT,
    CB_SAMPLE,
    PY_HELD,
    PY_MEASURED,
    PY_STATE,
    LawData,
    RigidChain,
)
from ..control.base import (
    DT_REL,
    Controller,
    Measurement,
    TorqueFunction,
    controller_jacobian,
    controller_output,
    finite_law_array,
    law_array,
    stage_note,
    torque_jacobian,
)
from ..control.digital import SampledLaw
from ..control.law_packing import pack_law
from ..model.arm import FlexibleArm

#: handle → the :class:`PythonLaw` of a running compiled integration
_LAW_PASSES: dict = {}


class PythonLaw:
    """The buffers a Python law shares with the kernels, and the law itself.

    Parameters
    ----------
    arm : FlexibleArm
        The truth model (its compiled chain is the plant).
    ctrl : Controller
        The law: a :class:`~flexpin.control.TorqueFunction` (kind PY_STATE, sees q and q̇) or any
        other controller (kind PY_MEASURED, sees the :class:`~flexpin.control.Measurement`).
    """

    def __init__(self, arm: FlexibleArm, ctrl: Controller, sampled: SampledLaw | None = None):
        self.arm, self.ctrl, self.sampled = arm, ctrl, sampled
        self.n, self.nj = arm.nq, arm.n_joints
        # (a sampled law keeps its states itself: the kernels integrate the plant only)
        self.nz = 0 if sampled is not None else int(ctrl.n_states)
        self.plain = isinstance(ctrl, TorqueFunction)
        n, nj, nz = self.n, self.nj, self.nz
        self.cb = np.zeros(6, dtype=np.int64)
        self.cb[CB_ADDRESS] = _LAW_CALLBACK_ADDRESS
        self.cb[CB_HANDLE] = id(self)
        # a controller with its own divergence check is asked after every accepted step
        self.cb[CB_CHECKS] = int(sampled is None and not self.plain and type(ctrl).diverged is not Controller.diverged)
        self.cb_in = np.zeros(1 + 2 * n + nz + 12)
        # a sampled law: [τ_k (held), t_{k+1}]
        self.cb_out = np.zeros(nj + 1) if sampled is not None else np.zeros(nj + nz)
        ncols = 2 * n + 1 if self.plain else 2 * nj + 12 + nz + 1
        self.cb_jac = np.zeros((nj + nz, ncols))
        #: the exception the law raised (the caller re-raises it), or None
        self.error: BaseException | None = None
        #: (samples, last good time, counters) of a run the law stopped, for its failed Result
        self.partial = None
        #: the last output of the law that was not finite (words for a failed run's message), or None
        self.nonfinite: tuple[float, str] | None = None  # (t, words)
        #: True when the law's own exception ended the run (its message then says all)
        self.raised = False
        self._who = self._what()  # (the law's name in messages, formed once)

    # ------------------------------------------------------------------ the packed law
    def law_data(self) -> LawData:
        """The law packed for the kernels: kind PY_STATE, PY_MEASURED or (a sampled law) PY_HELD
        with this object's buffers; the built-in laws' fields hold placeholders of the same types
        (one compiled specialisation for every law)."""
        cd = self.arm._chain
        rigid = RigidChain(cd.jtype, cd.axis, cd.relR, cd.relp, cd.ee, cd.eeR, cd.eep, cd.nq)  # (unused)
        kind = PY_HELD if self.sampled is not None else (PY_STATE if self.plain else PY_MEASURED)
        return pack_law(kind, rigid, rigid, cd, callback=(self.cb, self.cb_in, self.cb_out, self.cb_jac))

    def __enter__(self):
        _LAW_PASSES[id(self)] = self
        return self

    def __exit__(self, *exc):
        _LAW_PASSES.pop(id(self), None)
        return False

    def sample_outputs(self, kargs: tuple, ts: np.ndarray, X: np.ndarray) -> tuple:
        """(τ, ρ, ρ̇) at the output samples (rows of X at times ts) from the compiled
        ``sample_outputs``: the tip states in one kernel call, the law called back once per sample.

        Rows where the law failed (and every later row: a failed law is not called again) or the
        tip angles are undefined are not finite; the caller redoes them in Python, where a flexpin
        error becomes a NaN torque and any other exception propagates.  A KeyboardInterrupt the law
        saw is raised here."""
        from .._kernels import closed_loop  # (deferred for start-up time, as in _integrate_compiled)

        self.cb[CB_FAILED], self.error = 0, None
        with self:
            out = closed_loop.sample_outputs(*kargs, np.ascontiguousarray(ts), np.ascontiguousarray(X))
        error, self.error = self.error, None
        self.cb[CB_FAILED] = 0
        if error is not None and not isinstance(error, Exception):
            raise error
        return out

    # ------------------------------------------------------------------ what the callback computes
    def _unpack(self):
        # one copy of the buffer, whose slices the law gets: arrays of its own, which it may keep
        # or change without touching the kernels' state
        b, n, nz = self.cb_in.copy(), self.n, self.nz
        o = 1 + 2 * n + nz
        return float(b[0]), b[1 : 1 + n], b[1 + n : 1 + 2 * n], b[1 + 2 * n : o], b[o : o + 6], b[o + 6 : o + 12]

    def _measurement(self, q, v, rho, rho_dot) -> Measurement:
        # (views of the buffer copy _unpack made: a measurement is built only for a controller,
        # which gets no q or q̇ besides)
        nj = self.nj
        return Measurement(q[:nj], v[:nj], rho, rho_dot)

    def hold(self, t: float, y: Measurement) -> None:
        """A sampled law's sample at t_k: τ_k into ``cb_out``, with the next sample time."""
        s = self.sampled
        self.cb_out[: self.nj] = s.sample(t, y)
        self.cb_out[self.nj] = s.sample_time(s.k)

    def _what(self) -> str:
        return "torque function" if self.plain else f"controller {type(self.ctrl).__name__}"

    def _checked(self, a, shape, what: str, t: float) -> np.ndarray:
        return law_array(a, shape, what, self._who, t)

    def output(self, t, q, v, z, rho, rho_dot):
        """(τ, ż) of the law, checked (:func:`~flexpin.control.base.law_array`; NaN and inf pass,
        noted for the message of a run that then fails)."""
        nj, nz, who = self.nj, self.nz, self._who
        if self.plain:
            tau, zdot = law_array(self.ctrl.fn(t, q, v), (nj,), "a torque", who, t, False), _NO_STATES
            seen = (q, v)
        else:
            y = self._measurement(q, v, rho, rho_dot)
            tau, zdot = controller_output(self.ctrl, t, y, z, nj, nz, who=who)
            seen = (q[:nj], v[:nj], z, rho, rho_dot)
        note = stage_note(tau, zdot, seen, who, t)
        if note is not None:
            self.nonfinite = (t, note)
        return tau, zdot

    def jacobian(self, t, q, v, z, rho, rho_dot) -> np.ndarray:
        """The rows [τ; ż] of the law's Jacobian (columns as ``LawData.cb_jac``), with ∂/∂t by a
        forward difference from the τ, ż the kernel put into ``cb_out``."""
        n, nj, nz = self.n, self.nj, self.nz
        tau, zdot = self.cb_out[:nj].copy(), self.cb_out[nj:].copy()
        dt = DT_REL * max(1.0, abs(t))
        out = self.cb_jac
        if self.plain:
            fn = self.ctrl
            dtau_dt = None
            if fn.jacobian_fn is not None:
                out[:, :n], out[:, n : 2 * n], dtau_dt = torque_jacobian(fn, t, q.copy(), v.copy(), nj)
            else:
                out[:, :n], out[:, n : 2 * n] = _forward_differences(fn.fn, t, q, v, tau)
            if dtau_dt is None:
                tau1 = self._checked(fn.fn(t + dt, q.copy(), v.copy()), (nj,), "a torque", t + dt)
                dtau_dt = (tau1 - tau) / dt
            out[:, 2 * n] = dtau_dt
            return out
        y = self._measurement(q.copy(), v.copy(), rho.copy(), rho_dot.copy())  # (q, v, … serve ∂/∂t below)
        ny = 2 * nj + 12
        dtau_dy, dtau_dz, dzd_dy, dzd_dz, time = controller_jacobian(self.ctrl, t, y, z.copy(), nj, nz)
        out[:nj, :ny], out[:nj, ny : ny + nz] = dtau_dy, dtau_dz
        out[nj:, :ny], out[nj:, ny : ny + nz] = dzd_dy, dzd_dz
        if time is None:
            tau1, zdot1 = self.output(t + dt, q, v, z, rho, rho_dot)
            who = self._who
            tau1 = finite_law_array(tau1, "a torque", who, t + dt)
            zdot1 = finite_law_array(zdot1, "a state rate", who, t + dt)
            time = ((tau1 - tau) / dt, (zdot1 - zdot) / dt)
        out[:nj, ny + nz], out[nj:, ny + nz] = time
        return out


_NO_STATES = np.zeros(0)
_NO_STATES.flags.writeable = False  # (shared by every output of a law without states)


def _forward_differences(fn, t, q, v, tau0):
    """∂τ/∂q, ∂τ/∂q̇ of a torque function by forward differences from τ0 = fn(t, q, v) (2 n calls,
    steps 1e-7·max(1, |x_i|); each call gets arrays of its own, so a function that changes its
    arguments in place changes neither q, v nor the other calls' points)."""
    n = q.size
    x = np.concatenate([q, v])
    h = 1e-7 * np.maximum(1.0, np.abs(x))
    J = np.empty((tau0.size, 2 * n))
    # the 2n points as the rows of one block, row k moved in entry k: every call gets the two
    # halves of a row of its own (5 us a Jacobian more than shared arrays; two copies a call: 23 us)
    X = np.tile(x, (2 * n, 1))
    X.flat[:: 2 * n + 1] += h
    for k, row in enumerate(X):
        J[:, k] = fn(t, row[:n], row[n:])
    finite_law_array(J, "a torque at a forward-difference point (dtau/dq, dtau/dv)", "torque function", t)
    J -= tau0[:, None]
    J /= h
    return J[:, :n], J[:, n:]


def _law_pass(handle: int) -> int:
    """The callback of a Python law (``int64 f(int64 handle)``, :data:`LAW_CALLBACK`): reads the
    request and the state from the law's ``cb`` and ``cb_in``, writes τ and ż into ``cb_out``
    (CB_OUTPUT) or the Jacobian into ``cb_jac`` (CB_JACOBIAN), or asks the controller's
    ``diverged`` (CB_DIVERGED), then sets ``cb[CB_DONE]`` (2: diverged).  An exception is kept
    for the caller (the kernels see CB_DONE unset and stop the run)."""
    law = _LAW_PASSES[handle]
    try:
        t, q, v, z, rho, rho_dot = law._unpack()
        mode = law.cb[CB_MODE]
        done = 1
        if mode == CB_OUTPUT:
            tau, zdot = law.output(t, q, v, z, rho, rho_dot)
            law.cb_out[: law.nj] = tau
            law.cb_out[law.nj :] = zdot
        elif mode == CB_SAMPLE:  # a sampled law at t_k: the torque held until t_{k+1}
            law.hold(t, law._measurement(q, v, rho, rho_dot))
            if law.sampled.diverged_message is not None:
                done = 2
        elif mode == CB_DIVERGED:
            if law.ctrl.diverged(t, law._measurement(q, v, rho, rho_dot), z):
                done = 2
        else:
            law.jacobian(t, q, v, z, rho, rho_dot)
        law.cb[CB_DONE] = done
    except BaseException as exc:  # (KeyboardInterrupt included: re-raised by the caller)
        if law.error is None:
            law.error = exc
    return 0


#: the C entry (``int64 f(int64 handle)``) of :func:`_law_pass`, called by the kernels
LAW_CALLBACK = ctypes.CFUNCTYPE(ctypes.c_int64, ctypes.c_int64)(_law_pass)
_LAW_CALLBACK_ADDRESS = ctypes.cast(LAW_CALLBACK, ctypes.c_void_p).value


def pack_python_law(arm: FlexibleArm, ctrl: Controller, sampled: SampledLaw | None = None) -> PythonLaw:
    """A :class:`PythonLaw` for ``ctrl`` on ``arm`` (its ``law_data()`` goes to the kernels; use it
    as a context manager around the integration, which registers it for the callback).

    Parameters
    ----------
    arm : FlexibleArm
        The truth model, with a compiled chain.
    ctrl : Controller
        The Python law (for a sampled law: the held torque the plant sees).
    sampled : SampledLaw, optional
        A digital law, called back at its samples (kind PY_HELD).

    Returns
    -------
    PythonLaw
    """
    return PythonLaw(arm, ctrl, sampled)
