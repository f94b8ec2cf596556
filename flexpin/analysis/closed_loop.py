"""Closed-loop eigenvalues along the paper's manoeuvre (frozen-time linearisation).

The closed loop ẋ = f(t, x) is time-varying (the desired path moves), so "linearised about the
state" means, at each time t of the manoeuvre:

* the state on the path: θ = θ_d(t), θ̇ = θ̇_d(t) (``CycloidalTrajectory.joint``) and the
  **quasi-static deflection** q_e(t): the elastic rows of eq. (1) balanced for the rigid motion
  q̈ = col{θ̈_d, 0}, i.e. K_ee q_e = −(M_eθ θ̈_d + h_e) (a few fixed-point steps, M and h at the
  deflected q), with q̇_e, q̈_e its time derivatives (differences in t inside [0, T]: the cycloid's
  jerk jumps at both ends; zero at rest, t ≤ 0 or t ≥ T); the RNEA derivatives are taken at this reference acceleration
  (``linearize(..., qdd=)``), i.e. A(t) is the linearised error dynamics about the reference, the
  residual f(x*) − ẋ* neglected.  This is the deflection with which
  the booms actually carry the payload along the path.  Zero deflection was tried first and
  rejected: with q_e = 0 the booms transmit no force, the feed-forward torque (8·10⁴ N m at t = 5 s,
  15 t) then accelerates the light arm alone (|q̈_e| ~ 4·10⁴ s⁻²), and the ∂M/∂q q̈ terms of that
  fictitious acceleration gave frozen eigenvalues with real parts up to +330 s⁻¹ that describe no
  motion the arm can make;
* the adaptive law at its state z = â: by default â = a (the true parameters, where the
  feed-forward is exact); ``a_hat=`` gives another (e.g. â(0) = 0, the paper's start);
* A(t) = ∂f/∂x at that state (analytic, :func:`flexpin.analysis.linearisation`), t frozen.

Also tried and rejected: the Jacobian of f itself at the path state (RNEA derivatives at f's own
q̈): the controller's torque does not balance the booms there exactly, the light arm then shows
elastic accelerations of 10⁴–10⁶ s⁻², and the ∂M/∂q q̈ terms of that fictitious acceleration gave
real parts of +10² to +10³ s⁻¹ even for the uncontrolled arm.

Frozen-time eigenvalues are not a stability proof of the time-varying loop; they show which modes
the law destabilises or leaves marginal, and where along the path.

Structural zeros.  The adaptive law's â̇ = −Γ Wᵀ P_t s_μ makes the directions of â that W does not
see (10 parameters against 6 rows of W: the null space of A's â-columns) exact zero eigenvalues;
their number is the nullity of those columns, and that many eigenvalues nearest 0 are left out of
the largest real part (``n_zero``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..control import PaperGains, make_controller
from ..control.trajectory import CycloidalTrajectory
from ..errors import InputError
from ..model.arm import FlexibleArm
from .linearisation import linearize

#: singular values of A's â-columns below this fraction of the largest count as zero (null space of W)
ZERO_TOL = 1e-9


@dataclass
class ClosedLoopEigenvalues:
    """Frozen-time closed-loop eigenvalues along a path.

    Attributes
    ----------
    law : str
    mu : float
    payload_mass : float
    t : ndarray (k,)
    max_real : ndarray (k,)
        Largest real part at each time, structural zeros excluded (1/s).
    eigenvalues : list[ndarray]
        All eigenvalues at each time.
    n_zero : ndarray (k,)
        Number of structural zero eigenvalues left out.
    worst_mode_imag : ndarray (k,)
        |Im λ| of the eigenvalue with the largest real part (rad/s).
    """

    law: str
    mu: float
    payload_mass: float
    t: np.ndarray
    max_real: np.ndarray
    eigenvalues: list
    n_zero: np.ndarray
    worst_mode_imag: np.ndarray
    extra_label: str = ""

    @property
    def label(self) -> str:
        """e.g. ``fixed mu=0.99, 15000 kg``."""
        extra = f" {self.extra_label}" if self.extra_label else ""
        return f"{self.law} mu={self.mu:g}{extra}, {self.payload_mass:g} kg"


def quasi_static_deflection(
    arm: FlexibleArm, trajectory: CycloidalTrajectory, t: float, iterations: int = 60
) -> np.ndarray:
    """q_e with the elastic rows of eq. (1) balanced for the rigid motion of the path at time t.

    Parameters
    ----------
    arm : FlexibleArm
    trajectory : CycloidalTrajectory
    t : float
    iterations : int
        Fixed-point steps q_e ← q_e − K_ee⁻¹ r_e, r_e the elastic rows of M q̈ + h + K q at
        q̈ = col{θ̈_d, 0} (stops when a step is below 1e-14 of |q_e|).

    Returns
    -------
    ndarray (nq,)
        q = col{θ_d(t), q_e}.
    """
    nj, n = arm.n_joints, arm.nq
    th, thd, thdd = trajectory.joint(float(t))
    q, v, a = np.zeros(n), np.zeros(n), np.zeros(n)
    q[:nj], v[:nj], a[:nj] = th, thd, thdd
    if n == nj:
        return q
    Kee = arm.stiffness[nj:, nj:]
    for _ in range(int(iterations)):
        r = arm.inverse_dynamics(q, v, a) - arm.damping @ v
        step = np.linalg.solve(Kee, r[nj:])
        q[nj:] -= step
        if np.abs(step).max() <= 1e-14 * max(np.abs(q[nj:]).max(), 1e-300):
            break
    return q


def path_state(
    arm: FlexibleArm, trajectory: CycloidalTrajectory, t: float, dt: float = 1e-3
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The reference (q, v, q̈) at time t: θ_d(t) and its rates, the quasi-static deflection and its rates.

    Parameters
    ----------
    arm : FlexibleArm
    trajectory : CycloidalTrajectory
    t : float
    dt : float
        Step of the central differences giving q̇_e and q̈_e (s).

    Returns
    -------
    (ndarray, ndarray, ndarray)
    """
    nj = arm.n_joints
    q = quasi_static_deflection(arm, trajectory, t)
    _, thd, thdd = trajectory.joint(float(t))
    v, a = np.zeros(arm.nq), np.zeros(arm.nq)
    v[:nj], a[:nj] = thd, thdd
    if arm.nq > nj:
        # three points inside [0, T] (the cycloid's jerk jumps at both ends): central, else one-sided
        T = float(trajectory.T)
        if float(t) <= 0.0 or float(t) >= T:  # at rest before and after the manoeuvre
            return q, v, a
        c = min(max(float(t), dt), T - dt) if T > 2 * dt else float(t)
        qs = [quasi_static_deflection(arm, trajectory, c + k * dt)[nj:] for k in (-1, 0, 1)]
        d1 = (qs[2] - qs[0]) / (2.0 * dt)
        d2 = (qs[2] - 2.0 * qs[1] + qs[0]) / dt**2
        v[nj:] = d1 + (float(t) - c) * d2
        a[nj:] = d2
    return q, v, a


def closed_loop_eigenvalues(
    arm: FlexibleArm,
    law: str,
    mu: float = 0.99,
    times=None,
    *,
    trajectory=None,
    a_hat=None,
    gains: PaperGains | None = None,
    states=None,
) -> ClosedLoopEigenvalues:
    """Frozen-time eigenvalues of the closed loop along the manoeuvre.

    Parameters
    ----------
    arm : FlexibleArm
        Must carry a payload (the paper's gains are designed with it, as ``run_case`` does).
    law : {"pd", "fixed", "adaptive"}
    mu : float
        μ of the law.
    times : array_like, optional
        Times (s); 21 points over [0, T] by default.
    trajectory : CycloidalTrajectory, optional
        The paper's by default (``CycloidalTrajectory.paper(arm.rigid)``).
    a_hat : array_like (10,), optional
        The adaptive state â; the true parameters by default.
    gains : PaperGains, optional
        Default ``PaperGains.design(arm.payload, trajectory, mu=mu)``.
    states : sequence of (q, v, q̈), optional
        ``path_state(arm, trajectory, t)`` at each time, if already computed (the reference does not
        depend on the law, so several laws can share it).

    Returns
    -------
    ClosedLoopEigenvalues
    """
    if not isinstance(arm, FlexibleArm):
        raise InputError(f"arm: expected a flexpin.FlexibleArm, got {type(arm).__name__}")
    if arm.payload is None:
        raise InputError("arm: the truth model carries no payload; the paper's controllers need one")
    traj = trajectory or CycloidalTrajectory.paper(arm.rigid)
    g = gains or PaperGains.design(arm.payload, traj, mu=mu)
    ctrl = make_controller(law, arm, traj, g)
    times = np.linspace(0.0, traj.T, 21) if times is None else np.asarray(times, dtype=float)
    z = None
    if ctrl.n_states:
        z = arm.payload.params.copy() if a_hat is None else np.asarray(a_hat, dtype=float)
    if states is not None and len(states) != times.size:
        raise InputError(f"states: expected one (q, v, qdd) per time ({times.size}), got {len(states)}")
    mx, evs, nz, wi = [], [], [], []
    for i, t in enumerate(times):
        q, v, a = path_state(arm, traj, t) if states is None else states[i]
        ls = linearize(arm, q, v, controller=ctrl, t=float(t), z=z, qdd=a)
        ev = ls.eigenvalues()
        zero = np.zeros(ev.size, dtype=bool)
        if ctrl.n_states:
            # the z-columns of A (∂q̈/∂â = M⁻¹B Ĵ_θᵀ W, ∂â̇/∂â = 0) have rank ≤ 6: each direction of â in
            # their null space is an exact zero eigenvalue; leave out that many eigenvalues nearest 0
            cols = ls.A[:, 2 * arm.nq :]
            sv = np.linalg.svd(cols, compute_uv=False)
            nullity = int(cols.shape[1] - np.sum(sv > ZERO_TOL * max(sv.max(), 1e-300)))
            zero[np.argsort(np.abs(ev))[:nullity]] = True
        rest = ev[~zero]
        k = int(np.argmax(rest.real))
        mx.append(float(rest.real[k]))
        wi.append(float(abs(rest.imag[k])))
        nz.append(int(zero.sum()))
        evs.append(ev)
    extra = "" if not ctrl.n_states else ("a_hat=a" if a_hat is None else "a_hat given")
    if a_hat is not None and ctrl.n_states and not np.any(np.asarray(a_hat, dtype=float)):
        extra = "a_hat=0"
    return ClosedLoopEigenvalues(
        law, float(g.mu), float(arm.payload.mass), times, np.array(mx), evs, np.array(nz), np.array(wi), extra
    )
