"""The boundary between the truth model and a controller.

A controller receives a :class:`Measurement` — θ, θ̇, ρ, ρ̇, exactly what the paper allows it
to sense — and never the elastic coordinates q_e, which stay inside the truth model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError, SimulationDiverged


#: forward-difference step of ∂τ/∂t, ∂ż/∂t, relative to max(1, |t|): the integrators' step, and
#: the step of the laws that return ∂/∂t from their Jacobian themselves
DT_REL = 1e-7


@dataclass(frozen=True)
class Measurement:
    """What a controller may measure at time t (paper, Summary step 1).

    Attributes
    ----------
    theta, theta_dot : ndarray (n_joints,)
        Joint angles and rates.
    rho, rho_dot : ndarray (6,)
        Tip pose [x y z ψ1 ψ2 ψ3] and its rate (true, flexible tip).
    """

    theta: np.ndarray
    theta_dot: np.ndarray
    rho: np.ndarray
    rho_dot: np.ndarray

    def as_vector(self) -> np.ndarray:
        """y = col{θ, θ̇, ρ, ρ̇}."""
        return np.concatenate([self.theta, self.theta_dot, self.rho, self.rho_dot])

    @classmethod
    def from_vector(cls, y: np.ndarray, n_joints: int) -> "Measurement":
        """Inverse of :meth:`as_vector`."""
        n = n_joints
        return cls(y[:n], y[n : 2 * n], y[2 * n : 2 * n + 6], y[2 * n + 6 : 2 * n + 12])


class Controller:
    """Base class of controllers usable by :func:`flexpin.simulate`.

    A controller may carry internal states z (e.g. the adaptive estimates â) that are
    integrated together with the plant: ż = ``output(...)[1]``.

    Subclasses implement :meth:`output`; they may override :meth:`jacobian` with an
    analytic one (the default differentiates :meth:`output` numerically) and
    :meth:`diverged` to report a blow-up of their own states.

    The contract with the integrator (any subclass runs on the compiled plant):

    * :meth:`output` is called once per Rosenbrock stage (six per step attempt, plus the step's
      end point) with the measurement at that stage; it must be a function of (t, y, z) only —
      no hidden state that changes between calls — and return arrays of shapes (n_joints,) and
      (n_states,).
    * :meth:`jacobian` is called once per step, at the step's start; it need not be exact (it
      only enters the Rosenbrock matrix), but a poor one costs steps.  The default takes forward
      differences: 1 + 2 n_joints + 12 + n_states calls of :meth:`output`.  ∂/∂t is a forward
      difference of :meth:`output` (one more call per step) unless :meth:`jacobian` returns it
      too, as a fifth and sixth item (∂τ/∂t, ∂ż/∂t).
    * A :class:`~flexpin.errors.FlexpinError` raised by :meth:`output`, :meth:`jacobian` or
      :meth:`diverged` (at t = 0 too) ends the run as a failed :class:`~flexpin.Result` with its
      message; an :class:`~flexpin.errors.InputError` and any other exception (a bug) propagate.
      An output of the wrong shape, or not a pair (τ, ż), is an InputError.
    * A NaN or inf output rejects its stage's step, as any non-finite evaluation does (a stage is
      a trial point); if the run then fails, its message names the output.  A non-finite
      Jacobian (or ∂/∂t point) ends the run at once.
    * Every call gets arrays of its own (y's and z's): changing them in place changes nothing
      else.
    """

    #: Number of internal states z.
    n_states: int = 0
    #: Short name used in result files.
    name: str = "controller"

    def initial_state(self) -> np.ndarray:
        """z(0)."""
        return np.zeros(self.n_states)

    def output(self, t: float, y: Measurement, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(τ, ż) at time t for measurement y and internal state z."""
        raise NotImplementedError

    def jacobian(self, t: float, y: Measurement, z: np.ndarray):
        """(∂τ/∂y, ∂τ/∂z, ∂ż/∂y, ∂ż/∂z) with y = ``Measurement.as_vector()``.

        Used only by the implicit integrator's Rosenbrock matrix; the default takes forward
        differences of :meth:`output` (1 + 2 n_joints + 12 + n_states calls, steps
        1e-7·max(1, |x|): relative error ~1e-8, ample for that matrix).  An override may return
        (∂τ/∂t, ∂ż/∂t) as two more items, which saves the integrator its forward difference in t.
        """
        yv = y.as_vector()
        n = y.theta.size
        # (copies: an output that returns its own buffer, refilled by the next call, is fine)
        z = np.array(z, dtype=float)  # (every call gets a z of its own too)
        tau0, zd0 = (np.array(a, dtype=float) for a in self.output(t, Measurement.from_vector(yv.copy(), n), z.copy()))
        ny, nz = yv.size, z.size
        dtau_dy = np.zeros((tau0.size, ny))
        dzd_dy = np.zeros((zd0.size, ny))
        for i in range(ny):
            h = 1e-7 * max(1.0, abs(yv[i]))
            yp = yv.copy()
            yp[i] += h
            tp, zp = self.output(t, Measurement.from_vector(yp, n), z.copy())
            dtau_dy[:, i] = (np.asarray(tp) - tau0) / h
            dzd_dy[:, i] = (np.asarray(zp) - zd0) / h
        dtau_dz = np.zeros((tau0.size, nz))
        dzd_dz = np.zeros((zd0.size, nz))
        for i in range(nz):
            h = 1e-7 * max(1.0, abs(z[i]))
            zp_ = z.copy()
            zp_[i] += h
            tp, zp = self.output(t, Measurement.from_vector(yv.copy(), n), zp_)
            dtau_dz[:, i] = (np.asarray(tp) - tau0) / h
            dzd_dz[:, i] = (np.asarray(zp) - zd0) / h
        return dtau_dy, dtau_dz, dzd_dy, dzd_dz

    def _law_data(self):
        """This law packed for the compiled closed loop (:mod:`flexpin._kernels.closed_loop`), or
        None (the default: the integrator calls :meth:`output` and :meth:`jacobian`)."""
        return None

    def diverged(self, t: float, y: Measurement, z: np.ndarray) -> str | None:
        """A message if the controller's signals have blown up, else None."""
        return None


class TorqueFunction(Controller):
    """Wrap a plain callable ``torque(t, q, v) -> τ`` (open loop or state feedback).

    This is a *truth-side* input (it sees q and v); use :class:`Controller` subclasses for
    feedback laws that must respect the measurement boundary.  A plain callable passed to
    :func:`flexpin.simulate` is wrapped in one; wrap it yourself to give its Jacobian.

    Parameters
    ----------
    fn : callable
        ``fn(t, q, v) -> τ`` (n_joints,), called once per Rosenbrock stage.
    jacobian : callable, optional
        ``jacobian(t, q, v) -> (∂τ/∂q, ∂τ/∂v)``, each (n_joints, nq), called once per step;
        without it the integrator takes forward differences of ``fn`` (2 nq calls per step).
        An open-loop input τ(t) may return zeros.  It may return ∂τ/∂t (n_joints,) as a third
        item; otherwise ∂τ/∂t is a forward difference of ``fn`` (one more call per step).
    """

    name = "torque_function"

    def __init__(self, fn, jacobian=None):
        if not callable(fn):
            raise InputError(f"torque: TorqueFunction needs a callable fn(t, q, v) -> tau, got {type(fn).__name__}")
        if jacobian is not None and not callable(jacobian):
            raise InputError(
                f"torque: the jacobian of a TorqueFunction must be None or a callable jacobian(t, q, v) -> "
                f"(dtau/dq, dtau/dv), got {type(jacobian).__name__}"
            )
        self.fn = fn
        self.jacobian_fn = jacobian

    def _law_data(self):
        """The packed law of a callable whose class defines one (flexpin's own truth-side
        diagnostics define ``_law_data()`` for the compiled closed loop), else None.  Only the
        class counts: a wrapper that forwards attribute lookups to a packed law (or a mock) does
        not compute what that law computes."""
        packed = getattr(type(self.fn), "_law_data", None)
        return packed(self.fn) if callable(packed) else None


def law_array(a, shape: tuple, what: str, who: str, t: float, finite: bool = True) -> np.ndarray:
    """``a`` (a law's output or a piece of its Jacobian) as a float array of ``shape``.

    ``finite`` False lets NaN and inf through: a law's output at a Rosenbrock stage, a trial
    point whose non-finite evaluation rejects the step (the caller notes it with
    :func:`nonfinite_note`, for the message of a run that then fails); a Jacobian, taken at an
    accepted state, must be finite.

    Raises
    ------
    InputError
        Naming the law (``who``), the quantity and both shapes, when the shapes differ or ``a`` is
        not an array of real numbers (a bug in the law: it propagates).
    SimulationDiverged
        With ``finite``, when an entry is NaN or inf (the run ends as a failed
        :class:`~flexpin.Result` naming the law, the quantity and the time).
    """
    if type(a) is not np.ndarray or a.dtype != np.float64:
        try:
            complex_ = np.iscomplexobj(a)
            if not complex_:
                a = np.asarray(a, dtype=float)
        except (TypeError, ValueError) as exc:  # (a dict, strings, a ragged list, …)
            raise InputError(
                f"torque: the {who} returned {what} that is not an array of numbers at t = {t:.6g} s: "
                f"{type(a).__name__} {a!r:.60}; expected shape {shape}"
            ) from exc
        if complex_:
            raise InputError(
                f"torque: the {who} returned complex numbers as {what} at t = {t:.6g} s; expected real ones"
            )
    if a.shape != shape:
        raise InputError(f"torque: the {who} returned {what} of shape {np.shape(a)} at t = {t:.6g} s; expected {shape}")
    return finite_law_array(a, what, who, t) if finite else a


def finite_law_array(a: np.ndarray, what: str, who: str, t: float) -> np.ndarray:
    """``a`` (already checked by :func:`law_array`) if it is finite, else :class:`SimulationDiverged`
    naming it: for the points of a Jacobian (forward differences, the ∂/∂t point), which are
    taken at an accepted state."""
    if not np.isfinite(a).all():
        raise SimulationDiverged(nonfinite_note(a, what, who, t), t)
    return a


def nonfinite_note(a: np.ndarray, what: str, who: str, t: float) -> str | None:
    """The words for a law's output ``a`` that is not finite ("the torque function returned a
    torque that is not finite at t = …"), or None when it is finite."""
    bad = ~np.isfinite(a)
    if not bad.any():
        return None
    if a.ndim == 1 and a.size <= 12:
        where = np.array2string(a, precision=4)
    else:  # (a Jacobian: where, not the whole matrix)
        first = tuple(int(i) for i in np.argwhere(bad)[0])
        where = f"{int(bad.sum())} of its {a.size} entries (the first at index {first}, shape {a.shape})"
    return f"the {who} returned {what} that is not finite at t = {t:.6g} s: {where}"


def stage_note(tau: np.ndarray, zdot: np.ndarray, seen: tuple, who: str, t: float) -> str | None:
    """The words for a stage's non-finite output (τ, ż) of the law ``who``, or None: None too when
    an array the law was handed (``seen``) is not finite — the NaN is then not the law's doing.
    a·a is NaN or inf when an entry is (or above 1e154: :func:`nonfinite_note` then decides), so
    a finite output costs one dot product per array."""
    d = tau.dot(tau) + zdot.dot(zdot) if zdot.size else tau.dot(tau)
    if d - d == 0.0 or not all(np.isfinite(a).all() for a in seen):
        return None
    return nonfinite_note(tau, "a torque", who, t) or nonfinite_note(zdot, "a state rate", who, t)


def output_pair(ctrl: Controller, out, t: float, n_joints: int, n_states: int):
    """``out``, what ``ctrl.output`` returned, if it is a pair (τ, ż); else an InputError."""
    if type(out) is tuple and len(out) == 2:
        return out
    if not isinstance(out, (tuple, list)) or len(out) != 2:
        got = f"{len(out)} items" if isinstance(out, (tuple, list)) else f"{type(out).__name__}"
        raise InputError(
            f"controller: {type(ctrl).__name__}.output returned {got} at t = {t:.6g} s; expected the pair "
            f"(tau, zdot) of shapes ({n_joints},), ({n_states},)"
        )
    return out


def controller_output(
    ctrl: Controller,
    t: float,
    y: Measurement,
    z: np.ndarray,
    n_joints: int,
    n_states: int,
    finite: bool = False,
    who: str | None = None,
):
    """``ctrl.output(t, y, z)`` checked: (τ, ż) as float arrays of shapes (n_joints,), (n_states,).

    ``finite`` as in :func:`law_array` (False: NaN and inf pass, a stage being a trial point);
    ``who``, the controller's name in messages, is formed from its class when not given.

    Raises
    ------
    InputError
        When the controller returned anything but a pair, or a piece of the wrong shape.
    SimulationDiverged
        With ``finite``, when τ or ż is not finite.
    """
    who = f"controller {type(ctrl).__name__}" if who is None else who
    out = output_pair(ctrl, ctrl.output(t, y, z), t, n_joints, n_states)
    return (
        law_array(out[0], (n_joints,), "a torque", who, t, finite),
        law_array(out[1], (n_states,), "a state rate", who, t, finite),
    )


def controller_jacobian(ctrl: Controller, t: float, y: Measurement, z: np.ndarray, n_joints: int, n_states: int):
    """``ctrl.jacobian(t, y, z)`` checked: (∂τ/∂y, ∂τ/∂z, ∂ż/∂y, ∂ż/∂z, time) as float arrays of
    their shapes (y has 2 n_joints + 12 entries), where time is (∂τ/∂t, ∂ż/∂t) when the controller
    returned them, else None.

    Raises
    ------
    InputError
        When the controller returned neither 4 nor 6 items, or a piece of the wrong shape.
    SimulationDiverged
        When a piece is not finite.
    """
    J = ctrl.jacobian(t, y, z)
    J = tuple(J) if isinstance(J, (tuple, list)) else (J,)
    if len(J) not in (4, 6):
        raise InputError(
            f"controller: {type(ctrl).__name__}.jacobian returned {len(J)} items; expected 4 "
            "(dtau/dy, dtau/dz, dzdot/dy, dzdot/dz) or 6 (those, then dtau/dt, dzdot/dt)"
        )
    who, nj, nz, ny = f"controller {type(ctrl).__name__}", n_joints, n_states, 2 * n_joints + 12
    shapes = [((nj, ny), "dtau/dy"), ((nj, nz), "dtau/dz"), ((nz, ny), "dzdot/dy"), ((nz, nz), "dzdot/dz")]
    shapes += [((nj,), "dtau/dt"), ((nz,), "dzdot/dt")]
    J = [law_array(a, shape, what, who, t) for a, (shape, what) in zip(J, shapes)]
    return (*J[:4], (J[4], J[5]) if len(J) == 6 else None)


def torque_jacobian(fn: TorqueFunction, t: float, q: np.ndarray, v: np.ndarray, n_joints: int):
    """``fn.jacobian_fn(t, q, v)`` checked: (∂τ/∂q, ∂τ/∂v, ∂τ/∂t or None) as float arrays of
    shapes (n_joints, nq), (n_joints, nq), (n_joints,).

    Raises
    ------
    InputError
        When the Jacobian returned neither 2 nor 3 items, or a piece of the wrong shape.
    SimulationDiverged
        When a piece is not finite.
    """
    J = fn.jacobian_fn(t, q, v)
    J = tuple(J) if isinstance(J, (tuple, list)) else (J,)
    if len(J) not in (2, 3):
        raise InputError(
            f"torque: the Jacobian of the torque function returned {len(J)} items; expected 2 "
            "(dtau/dq, dtau/dv) or 3 (those, then dtau/dt)"
        )
    nj, n = n_joints, q.size
    shapes = [((nj, n), "a Jacobian dtau/dq"), ((nj, n), "a Jacobian dtau/dv"), ((nj,), "a time derivative dtau/dt")]
    J = [law_array(a, shape, what, "torque function", t) for a, (shape, what) in zip(J, shapes)]
    return J[0], J[1], (J[2] if len(J) == 3 else None)
