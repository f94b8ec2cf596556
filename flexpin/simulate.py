"""Closed-loop integration of the truth model, divergence detection, and :class:`Result`.

State x = col{q, v, z}: coordinates, velocities and the controller's internal states.
The closed loop is stiff (undamped stretch/torsion modes near 1 100–2 900 rad/s, controller
damping poles near −10⁴ s⁻¹), so the default integrator is the L-stable Rosenbrock method
RODAS4 (:mod:`flexpin.integrators`) with the exact Jacobian of :meth:`_ClosedLoop.jacobian`
(Pinocchio's RNEA and frame-velocity derivatives, the controller's analytic Jacobian);
scipy's Radau IIA is available as ``method="radau"``.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin
from scipy.integrate import Radau

from ._checks import positive, vector
from .arm import FlexibleArm
from .errors import InputError
from .integrators import Rodas4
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
    """f(t, x) and its Jacobian for an arm driven by a controller."""

    def __init__(self, arm: FlexibleArm, controller: Controller):
        self.arm = arm
        self.ctrl = controller
        self.n = arm.nq
        self.nj = arm.n_joints
        self.nz = controller.n_states
        self.nfev = 0
        self.njev = 0

    def split(self, x):
        n = self.n
        return x[:n], x[n:2 * n], x[2 * n:]

    def measurement(self, q, v) -> Measurement:
        rho, rho_dot = self.arm._tip_state(q, v)
        nj = self.nj
        return Measurement(q[:nj].copy(), v[:nj].copy(), rho, rho_dot)

    def torque(self, t, q, v, z):
        if isinstance(self.ctrl, TorqueFunction):
            return np.asarray(self.ctrl.fn(t, q, v), dtype=float), np.zeros(0)
        return self.ctrl.output(t, self.measurement(q, v), z)

    def __call__(self, t, x):
        self.nfev += 1
        q, v, z = self.split(x)
        tau, zdot = self.torque(t, q, v, z)
        a = self.arm._accel(q, v, tau)
        return np.concatenate([v, a, zdot])

    def jacobian(self, t, x):
        """∂f/∂x: Pinocchio RNEA derivatives for the plant, chain rule through the measurement."""
        self.njev += 1
        arm, n, nj, nz = self.arm, self.n, self.nj, self.nz
        q, v, z = self.split(x)
        T, Tt = arm.T, arm._Tt
        qf, vf = T @ q, T @ v
        if isinstance(self.ctrl, TorqueFunction):
            tau = np.asarray(self.ctrl.fn(t, q, v), dtype=float)
            dtq, dtv, dtz = self._fd_torque(t, q, v)
            dzq = dzv = dzz = None
        else:
            rho, rho_dot, Jtip, drho_dot_dq = arm._tip_state_derivatives(q, v)
            y = Measurement(q[:nj].copy(), v[:nj].copy(), rho, rho_dot)
            tau, _ = self.ctrl.output(t, y, z)
            dtau_dy, dtau_dz, dzd_dy, dzd_dz = self.ctrl.jacobian(t, y, z)
            # y = col{θ, θ̇, ρ, ρ̇}: ∂y/∂q = [E; 0; J; ∂ρ̇/∂q], ∂y/∂v = [0; E; 0; J]
            def chain_q(D):
                return np.hstack([D[:, :nj], np.zeros((D.shape[0], n - nj))]) + D[:, 2 * nj:2 * nj + 6] @ Jtip \
                    + D[:, 2 * nj + 6:] @ drho_dot_dq

            def chain_v(D):
                return np.hstack([D[:, nj:2 * nj], np.zeros((D.shape[0], n - nj))]) + D[:, 2 * nj + 6:] @ Jtip

            dtq, dtv, dtz = chain_q(dtau_dy), chain_v(dtau_dy), dtau_dz
            dzq, dzv, dzz = chain_q(dzd_dy), chain_v(dzd_dy), dzd_dz
        a, M = arm._accel_and_mass(q, v, tau)
        dtau_q, dtau_v, _ = pin.computeRNEADerivatives(arm.model, arm.data, qf, vf, T @ a)
        Rq = Tt @ dtau_q @ T + arm.stiffness
        Rv = Tt @ dtau_v @ T + arm.damping
        Rq[:nj] -= dtq
        Rv[:nj] -= dtv
        blocks = [-Rq, -Rv]
        if nz:
            Bz = np.zeros((n, nz))
            Bz[:nj] = dtz
            blocks.append(Bz)
        sol = np.linalg.solve(M, np.hstack(blocks))
        J = np.zeros((2 * n + nz, 2 * n + nz))
        J[:n, n:2 * n] = np.eye(n)
        J[n:2 * n, :] = sol
        if nz:
            J[2 * n:, :n] = dzq
            J[2 * n:, n:2 * n] = dzv
            J[2 * n:, 2 * n:] = dzz
        return J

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


def _as_controller(torque) -> Controller:
    if isinstance(torque, Controller):
        return torque
    if callable(torque):
        return TorqueFunction(torque)
    raise InputError("torque: expected a callable torque(t, q, v) -> tau or a flexpin Controller")


def simulate(arm: FlexibleArm, torque, t_final: float, q0=None, v0=None, dt_out: float = 0.01,
             rtol: float = 1e-6, atol: float | None = None, max_step: float = np.inf,
             elastic_bound: float | None = None, progress=None, meta: dict | None = None,
             method: str = "rodas4") -> Result:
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
        ``progress(t)`` called after every accepted step (e.g. a tqdm update).
    meta : dict, optional
        Stored in :attr:`Result.meta`.
    method : {"rodas4", "radau"}
        Integrator: RODAS4 (:mod:`flexpin.integrators`, linearly implicit, one exact Jacobian and
        LU per step) or scipy's Radau IIA (simplified Newton).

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
    if method == "rodas4":
        solver = Rodas4(loop, loop.jacobian, 0.0, x0, t_final, rtol=rtol, atol=atol, max_step=max_step)
        dense_of = lambda s: s.dense  # noqa: E731
    elif method == "radau":
        solver = Radau(loop, 0.0, x0, t_final, rtol=rtol, atol=atol, jac=loop.jacobian, max_step=max_step)
        dense_of = lambda s: s.dense_output()  # noqa: E731
    else:
        raise InputError(f"method: must be 'rodas4' or 'radau', got {method!r}")
    k = 1
    n_steps = 0
    t_good = 0.0
    while k < len(t_out):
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
            why = ctrl.diverged(solver.t, loop.measurement(q, v), z)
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
    for ti, qi, vi, zi in zip(T, Q, V, Z):
        taus.append(loop.torque(ti, qi, vi, zi)[0])
        r, rd = arm.tip_state(qi, vi)
        rhos.append(r)
        rhods.append(rd)
    nlu = solver.stats.nlu if method == "rodas4" else int(getattr(solver, "nlu", 0))
    stats = dict(method=method, rtol=rtol, n_steps=n_steps, nfev=loop.nfev, njev=loop.njev, nlu=nlu,
                 wall_s=wall)
    if method == "rodas4":
        stats["n_rejected"] = solver.stats.n_rejected
    return Result(T, Q, V, Z, np.array(taus).reshape(len(T), arm.n_joints), np.array(rhos).reshape(len(T), 6),
                  np.array(rhods).reshape(len(T), 6), status, message,
                  float(T[-1]) if status == "ok" else float(t_good), stats, dict(meta or {}))
