"""The closed loop evaluated from Python: f(t, x) and its exact Jacobian for any law.

State x = col{q, v, z}: coordinates, velocities and the controller's internal states.  The plant
is the arm's compiled chain (or its fine Pinocchio model), the law a :class:`~flexpin.control.Controller`
(or a plain torque callable); the Jacobian is Pinocchio's RNEA and frame-velocity derivatives for
the plant and the controller's own Jacobian, chained through the measurement.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .._kernels.layouts import EULER_SINGULAR_COS, MU_TIP
from ..control.base import (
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
from ..control.mu_tip import MuTipController
from ..errors import SingularityError
from ..model.arm import FlexibleArm
from .derivatives import _fine_derivatives
from .python_law import _forward_differences


def own_copy(y: Measurement) -> Measurement:
    """A copy of y with arrays of its own (what a law gets)."""
    return Measurement(y.theta.copy(), y.theta_dot.copy(), y.rho.copy(), y.rho_dot.copy())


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
        #: the last output of the law that was not finite (words for a failed run's message), or None
        self.nonfinite: tuple[float, str] | None = None  # (t, words)

    def use_compiled(self, law) -> tuple:
        """Evaluate with the compiled closed loop (:mod:`flexpin._kernels.closed_loop`) of the packed
        law; returns its kernel arguments (plant, K, D, law)."""
        from .._kernels import closed_loop  # (deferred for start-up time: numba's import costs ~0.3 s)

        self._ck = closed_loop
        arm = self.arm
        self._kargs = (arm._chain, np.ascontiguousarray(arm.stiffness), np.ascontiguousarray(arm.damping), law)
        return self._kargs

    def split(self, x):
        n = self.n
        return x[:n], x[n : 2 * n], x[2 * n :]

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

    def _what(self) -> str:
        return "torque function" if self._plain else f"controller {type(self.ctrl).__name__}"

    def _law(self, t, q, v, z, y: Measurement):
        """(τ, ż) of the law at (q, q̇, z) with measurement y, checked (:func:`law_array`); the law
        gets arrays of its own, as on the compiled path, so changing them in place changes neither
        the state nor the cached evaluation."""
        if self._plain:
            tau = law_array(self.ctrl.fn(t, q.copy(), v.copy()), (self.nj,), "a torque", self._what(), t, finite=False)
            zdot = np.zeros(0)
        else:
            tau, zdot = controller_output(self.ctrl, t, own_copy(y), z.copy(), self.nj, self.nz)
        # copies: an output that is the law's own buffer, refilled by its next call, is kept as it was
        tau, zdot = np.array(tau), np.array(zdot)
        # (a stage's non-finite output rejects the step; if the run then fails, its message says why)
        note = stage_note(tau, zdot, (q, v, z), self._what(), t)
        if note is not None:
            self.nonfinite = (t, note)
        return tau, zdot

    def _law_at(self, t, q, v, z, y: Measurement):
        """:meth:`_law` at a Jacobian's point (the ∂/∂t difference), which must be finite."""
        tau, zdot = self._law(t, q, v, z, y)
        return finite_law_array(tau, "a torque", self._what(), t), finite_law_array(
            zdot, "a state rate", self._what(), t
        )

    def torque(self, t, q, v, z):
        return self._law(t, q, v, z, None if self._plain else self.measurement(q, v))

    def _evaluate(self, t, x):
        """(M, q̈, τ, ż, y): one plant evaluation and one controller output."""
        if self._kargs is not None:
            _, M, qdd, tau, zdot, rho, rho_dot = self._ck.closed_loop_f(*self._kargs, float(t), x)
            if np.all(np.isfinite(qdd)) and np.all(np.isfinite(tau)):
                n, nj = self.n, self.nj
                y = Measurement(x[:nj].copy(), x[n : n + nj].copy(), rho, rho_dot)
                self._last = (t, x.copy(), M, qdd, tau, zdot, y)
                return M, qdd, tau, zdot, y
            # not finite: the Python path explains an Euler singularity (or returns the same NaN)
        q, v, z = self.split(x)
        # (a torque function does not see the tip angles: NaN where they are undefined, as compiled)
        M, nvec, rho, rho_dot = self.arm._state_terms(q, v, explain=not self._plain)
        nj = self.nj
        y = Measurement(q[:nj].copy(), v[:nj].copy(), rho, rho_dot)
        tau, zdot = self._law(t, q, v, z, y)
        qdd = self.arm._kernels.accel(M, nvec, tau)
        self._last = (t, x.copy(), M, qdd, tau, zdot, y)  # a copy: callers may reuse x
        return M, qdd, tau, zdot, y

    def __call__(self, t, x):
        self.nfev += 1
        _, qdd, _, zdot, _ = self._evaluate(t, x)
        n = self.n
        out = np.empty(x.size)
        out[:n] = x[n : 2 * n]
        out[n : 2 * n] = qdd
        out[2 * n :] = zdot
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
            return self._ck.jacobian(
                *self._kargs, float(t), x, M, tau, zdot, y.rho, y.rho_dot, *_fine_derivatives(arm, q, v, qdd), dt
            )
        # user code first (torque functions and controllers may use Pinocchio on arm.data,
        # which would overwrite the RNEA-derivative matrices Pinocchio returns by reference)
        if self._plain:
            dtq, dtv, dtz, dtau_dt = self._fd_torque(t, q, v)
            dzq = dzv = np.zeros((0, n))
            dzz = np.zeros((0, 0))
            if dtau_dt is None:
                dtau_dt = (self._law_at(t + dt, q, v, z, y)[0] - tau) / dt
            dzdt = np.zeros(0)
        else:
            dtau_dy, dtau_dz, dzd_dy, dzd_dz, time = controller_jacobian(
                self.ctrl, t, own_copy(y), z.copy(), nj, zdot.size
            )
            if time is None:
                tau1, zdot1 = self._law_at(t + dt, q, v, z, y)
                time = ((tau1 - tau) / dt, (zdot1 - zdot) / dt)
            dtau_dt, dzdt = time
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
        return kern.closed_loop_jacobian(
            M,
            kern.project(dtau_q, ptr, col, val, n),
            kern.project(dtau_v, ptr, col, val, n),
            arm.tangent_stiffness(q),  # K (+ the geometric-stiffening tangent)
            arm.damping,
            np.ascontiguousarray(dtq),
            np.ascontiguousarray(dtv),
            np.ascontiguousarray(dtz, dtype=float),
            dtau_dt,
            np.ascontiguousarray(dzq),
            np.ascontiguousarray(dzv),
            np.ascontiguousarray(dzz, dtype=float),
            dzdt,
        )

    def euler_explanation(self, t: float, y, near: float | None = None) -> str | None:
        """Why a run stopped at the 3-2-1 Euler singularity, or None if it is not there.

        The compiled evaluations mark such a stage NaN and reject the step, where the Python path
        raises :class:`~flexpin.errors.SingularityError`; either way the step size collapses.
        Checks the measured tip at y, and for a μ-tip law (which uses ρ_d) its desired path at t,
        against 10× the singularity threshold.

        Parameters
        ----------
        t : float
        y : ndarray
            The state col{q, v, z} where the run stopped.
        near : float, optional
            Also explain a stop where cos ψ2 of the tip (or of ρ_d) is below this (e.g. a step
            size that stalled on the way there: S(ψ)⁻¹ and P_t⁻¹ grow as 1/cos ψ2).

        Returns
        -------
        str or None
        """
        try:
            self._evaluate(t, y)  # raises at the singularity itself (tip or desired path)
        except SingularityError as exc:
            return str(exc)
        arm = self.arm
        R = arm.tip_placement(y[: arm.nq]).rotation
        c2 = float(np.hypot(R[0, 0], R[1, 0]))
        if c2 < 10 * EULER_SINGULAR_COS:
            return (
                "tip orientation is at the 3-2-1 Euler singularity |psi2| = pi/2 (psi1 and psi3 undefined): "
                "choose a trajectory that keeps |psi2| < pi/2"
            )
        if near is not None and c2 < near:
            return (
                f"the tip approaches the 3-2-1 Euler singularity |psi2| = pi/2 (cos psi2 = {c2:.3g}), where "
                "S(psi)^-1 and P_t^-1 grow as 1/cos psi2 and the step size collapsed: choose a trajectory "
                "that keeps |psi2| away from pi/2"
            )
        trajectory = getattr(self.ctrl, "trajectory", None)
        uses_rho_d = (
            (self._kargs[3].kind == MU_TIP) if self._kargs is not None else isinstance(self.ctrl, MuTipController)
        )
        if trajectory is not None and uses_rho_d:
            try:
                psi2 = float(trajectory(float(t)).rho[4])
            except SingularityError as exc:
                return str(exc)
            if abs(np.cos(psi2)) < (10 * EULER_SINGULAR_COS if near is None else near):
                return (
                    f"the desired path reaches the 3-2-1 Euler singularity |psi2| = pi/2 (psi2 = {psi2:.6g} rad), "
                    "where S(psi) and P_t are not invertible: keep |psi2| < pi/2"
                )
        return None

    def _fd_torque(self, t, q, v):
        """∂τ/∂q, ∂τ/∂v of a plain torque callable: its own ``jacobian`` when it has one, else
        forward differences (n + n + 1 calls; relative error ~1e-8, ample for the Rosenbrock
        matrix)."""
        fn = self.ctrl.fn
        if self.ctrl.jacobian_fn is not None:
            dq, dv, dtau_dt = torque_jacobian(self.ctrl, t, q.copy(), v.copy(), self.nj)
            return dq, dv, np.zeros((self.nj, 0)), dtau_dt
        tau0 = law_array(fn(t, q.copy(), v.copy()), (self.nj,), "a torque", "torque function", t).copy()
        dq, dv = _forward_differences(fn, t, q, v, finite_law_array(tau0, "a torque", "torque function", t))
        return dq, dv, np.zeros((self.nj, 0)), None
