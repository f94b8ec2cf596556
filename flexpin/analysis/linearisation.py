"""Analytic linearisation of the truth model (eq. 1), open loop or closed by a controller.

State x = col{q, v, z} (z: the controller's own states, e.g. â of the adaptive law; empty when
torque-driven), input u = τ (an extra joint torque added to the controller's torque when the loop
is closed), and

    f(t, x) = col{v,  M⁻¹(q) [B (τ_c(t, y, z) + u) − h(q, v) − D v − K q],  ż(t, y, z)}

with the measurement y = col{θ, θ̇, ρ, ρ̇}.  The Jacobians are analytic:

* ∂q̈/∂(q, v) = M⁻¹ [B ∂τ − Tᵀ ∂RNEA/∂(q_f, v_f) T − (K, D)], Pinocchio's RNEA derivatives on the
  fine model evaluated at (T q, T v, T q̈) — the ∂M/∂q q̈ term is inside ∂RNEA/∂q — projected by
  the fine map T (as ``flexpin.sim.closed_loop._ClosedLoop`` does for the integrator);
* the tip: ``arm.tip_state_derivatives`` (J = ∂ρ/∂q and ∂ρ̇/∂q from Pinocchio's frame-velocity
  derivatives);
* the controller: its analytic ``jacobian()`` in y, chained to (q, v) through ∂y/∂q =
  [E; 0; J; ∂ρ̇/∂q], ∂y/∂v = [0; E; 0; J].

Outputs, in this order: ρ̇ (6), ρ̇_μ = J_θ θ̇ + μ J_e q̇_e (6, eq. 2), θ̇ (n_joints), q_e (n_modes),
ρ (6).  D (feedthrough) is zero.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from .._checks import vector
from ..model.arm import FlexibleArm
from ..control.base import Controller, Measurement, controller_jacobian
from ..errors import InputError
from ..model.payload import PARAM_NAMES

#: names of the six tip coordinates ρ = [x y z ψ1 ψ2 ψ3]
RHO_NAMES = ("x", "y", "z", "psi1", "psi2", "psi3")
#: the paper's μ (used for the ρ̇_μ outputs when neither ``mu`` nor a controller gives one)
PAPER_MU = 0.99


@dataclass
class LinearSystem:
    """ẋ = A x + B u, y = C x + D u about an operating point (deviations from it).

    Attributes
    ----------
    A, B, C, D : ndarray
    state_names, input_names, output_names : list[str]
        ``q:<coordinate>``, ``v:<coordinate>``, ``z:<state>``; ``tau:<joint>``;
        ``rho_dot:<x..psi3>``, ``rho_dot_mu:<..>``, ``theta_dot:<joint>``, ``q_e:<link.mode>``,
        ``rho:<..>``.
    x0, u0 : ndarray
        The operating point (state and input).
    t : float
        The time of the linearisation (closed loop: the controller's desired path moves).
    mu : float
        μ of the ρ̇_μ outputs.
    closed_loop : bool
        True when a controller closes the loop (then u is a torque added to its output).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    state_names: list
    input_names: list
    output_names: list
    x0: np.ndarray = field(default_factory=lambda: np.zeros(0))
    u0: np.ndarray = field(default_factory=lambda: np.zeros(0))
    t: float = 0.0
    mu: float = PAPER_MU
    closed_loop: bool = False

    @property
    def n_states(self) -> int:
        """Number of states."""
        return self.A.shape[0]

    def output_rows(self, prefix: str) -> np.ndarray:
        """Indices of the outputs whose names start with ``prefix + ':'`` (e.g. ``"rho_dot_mu"``)."""
        rows = [i for i, n in enumerate(self.output_names) if n.split(":", 1)[0] == prefix]
        if not rows:
            groups = sorted({n.split(":", 1)[0] for n in self.output_names})
            raise InputError(f"outputs: no output group {prefix!r}; groups are {groups}")
        return np.array(rows)

    def select(self, outputs: str | None = None) -> "LinearSystem":
        """The same system keeping only one output group (``"rho_dot"``, ``"rho_dot_mu"``, …)."""
        if outputs is None:
            return self
        r = self.output_rows(outputs)
        return LinearSystem(
            self.A,
            self.B,
            self.C[r],
            self.D[r],
            list(self.state_names),
            list(self.input_names),
            [self.output_names[i] for i in r],
            self.x0,
            self.u0,
            self.t,
            self.mu,
            self.closed_loop,
        )

    def eigenvalues(self) -> np.ndarray:
        """Eigenvalues of A, sorted by real part (largest last)."""
        ev = np.linalg.eigvals(self.A)
        return ev[np.argsort(ev.real, kind="stable")]

    def to_control(self):
        """This system as a python-control ``StateSpace`` (names kept).

        Returns
        -------
        control.StateSpace

        Raises
        ------
        InputError
            When python-control is not installed (``pip install -e '.[control]'``).
        """
        try:
            import control
        except ImportError as exc:
            raise InputError(
                "to_control: python-control is not installed; install the optional extra with "
                "`pip install -e '.[control]'` (or `pip install control`)"
            ) from exc
        return control.ss(
            self.A,
            self.B,
            self.C,
            self.D,
            states=list(self.state_names),
            inputs=list(self.input_names),
            outputs=list(self.output_names),
        )


def _fine_rnea_derivatives(arm: FlexibleArm, q, v, qdd) -> tuple[np.ndarray, np.ndarray]:
    """Tᵀ ∂RNEA/∂q_f T and Tᵀ ∂RNEA/∂v_f T at the fine state T (q, v, q̈) (copies)."""
    T = arm.T
    dq, dv, _ = pin.computeRNEADerivatives(arm.model, arm.data, T @ q, T @ v, T @ qdd)
    return T.T @ np.array(dq) @ T, T.T @ np.array(dv) @ T


def _chain(d_dy: np.ndarray, J: np.ndarray, drho_dot_dq: np.ndarray, nj: int) -> tuple[np.ndarray, np.ndarray]:
    """(∂·/∂q, ∂·/∂v) of a function of y = col{θ, θ̇, ρ, ρ̇} whose ∂·/∂y is ``d_dy``."""
    d_th, d_thd = d_dy[:, :nj], d_dy[:, nj : 2 * nj]
    d_r, d_rd = d_dy[:, 2 * nj : 2 * nj + 6], d_dy[:, 2 * nj + 6 : 2 * nj + 12]
    dq = d_r @ J + d_rd @ drho_dot_dq
    dq[:, :nj] += d_th
    dv = d_rd @ J
    dv[:, :nj] += d_thd
    return dq, dv


def state_names(arm: FlexibleArm, controller: Controller | None = None) -> list[str]:
    """Names of x = col{q, v, z} for an arm (and a controller's states)."""
    names = [f"q:{c}" for c in arm.coordinate_names] + [f"v:{c}" for c in arm.coordinate_names]
    nz = 0 if controller is None else int(controller.n_states)
    if nz:
        labels = None
        if nz == 10 and getattr(controller, "adaptive", False):
            labels = list(PARAM_NAMES)
        names += [f"z:{labels[i] if labels else i}" for i in range(nz)]
    return names


def output_names(arm: FlexibleArm) -> list[str]:
    """Names of the outputs ρ̇, ρ̇_μ, θ̇, q_e, ρ."""
    return (
        [f"rho_dot:{n}" for n in RHO_NAMES]
        + [f"rho_dot_mu:{n}" for n in RHO_NAMES]
        + [f"theta_dot:{j}" for j in arm.joint_names]
        + [f"q_e:{c}" for c in arm.coordinate_names[arm.n_joints :]]
        + [f"rho:{n}" for n in RHO_NAMES]
    )


def output_matrix(arm: FlexibleArm, q: np.ndarray, v: np.ndarray, mu: float) -> np.ndarray:
    """C = ∂(ρ̇, ρ̇_μ, θ̇, q_e, ρ)/∂(q, v) at (q, v) (analytic, from the tip derivatives).

    ρ̇_μ = ρ̇ − (1 − μ) J_e q̇_e, and ∂(J_e q̇_e)/∂q is the ∂ρ̇/∂q of the velocity col{0, q̇_e}.
    """
    n, nj = arm.nq, arm.n_joints
    _, _, J, drd_dq = arm.tip_state_derivatives(q, v)
    ve = v.copy()
    ve[:nj] = 0.0
    _, _, _, dJe_dq = arm.tip_state_derivatives(q, ve)
    ne = n - nj
    C = np.zeros((18 + nj + ne, 2 * n))
    C[0:6, :n], C[0:6, n:] = drd_dq, J
    C[6:12, :n] = drd_dq - (1.0 - mu) * dJe_dq
    C[6:12, n:] = J
    C[6:12, n + nj :] *= mu
    C[12 : 12 + nj, n : n + nj] = np.eye(nj)
    C[12 + nj : 12 + nj + ne, nj:n] = np.eye(ne)
    C[12 + nj + ne :, :n] = J
    return C


def linearize(
    arm: FlexibleArm,
    q=None,
    v=None,
    tau=None,
    controller: Controller | None = None,
    *,
    t: float = 0.0,
    z=None,
    mu: float | None = None,
    qdd=None,
) -> LinearSystem:
    """Linearise the truth model about a state, torque-driven or closed by a controller.

    Parameters
    ----------
    arm : FlexibleArm
    q, v : array_like (nq,), optional
        The state; zeros by default.
    tau : array_like (n_joints,), optional
        The joint torque at the operating point (torque-driven), or the extra torque added to the
        controller's (closed loop); zero by default.
    controller : Controller, optional
        Closes the loop: its states z join the state and its analytic ``jacobian()`` enters A.
    t : float
        Time of the linearisation (the controller's desired path depends on it).
    z : array_like, optional
        The controller's states; ``controller.initial_state()`` by default.
    mu : float, optional
        μ of the ρ̇_μ outputs; the controller's μ, else the paper's 0.99.
    qdd : array_like (nq,), optional
        Linearise about a reference motion with this acceleration: the RNEA derivatives (hence the
        ∂M/∂q q̈ terms) are taken at ``qdd`` instead of at f's own q̈ at the state.  For a state on an
        actual solution the two coincide; for a reference that is not one (e.g. a path with a
        quasi-static deflection) this is the linearised error dynamics about the reference, the
        residual f(x*) − ẋ* neglected.  Default: f's own q̈ (the Jacobian of f).

    Returns
    -------
    LinearSystem
        A, B (input τ), C (outputs ρ̇, ρ̇_μ, θ̇, q_e, ρ), D = 0 and the names.
    """
    if not isinstance(arm, FlexibleArm):
        raise InputError(f"arm: expected a flexpin.FlexibleArm, got {type(arm).__name__}")
    n, nj = arm.nq, arm.n_joints
    q = np.zeros(n) if q is None else vector(q, n, "q")
    v = np.zeros(n) if v is None else vector(v, n, "v")
    u0 = np.zeros(nj) if tau is None else vector(tau, nj, "tau")
    if mu is None:
        mu = float(getattr(controller, "mu", PAPER_MU))
    mu = float(mu)
    if not np.isfinite(mu):
        raise InputError(f"mu: expected a finite number, got {mu!r}")
    t = float(t)
    if controller is not None and not isinstance(controller, Controller):
        raise InputError(f"controller: expected a flexpin.Controller, got {type(controller).__name__}")
    nz = 0 if controller is None else int(controller.n_states)
    tau_total = u0.copy()
    if controller is not None:
        z = controller.initial_state() if z is None else vector(z, nz, "z")
        rho, rho_dot = arm.tip_state(q, v)
        y = Measurement(q[:nj].copy(), v[:nj].copy(), rho, rho_dot)
        tau_c, _ = controller.output(t, y, z)
        tau_total = tau_total + np.asarray(tau_c, dtype=float)
        dtau_dy, dtau_dz, dzd_dy, dzd_dz = controller_jacobian(controller, t, y, z, nj, nz)[:4]
    else:
        z = np.zeros(0)
    M = arm.mass_matrix(q)
    qdd = arm.forward_dynamics(q, v, tau_total) if qdd is None else vector(qdd, n, "qdd")
    Rq, Rv = _fine_rnea_derivatives(arm, q, v, qdd)
    K, Dm = arm.tangent_stiffness(q), arm.damping  # K + the geometric-stiffening tangent at q
    N = 2 * n + nz
    rhs = np.zeros((n, N))
    rhs[:, :n] = -(Rq + K)
    rhs[:, n : 2 * n] = -(Rv + Dm)
    A = np.zeros((N, N))
    A[:n, n : 2 * n] = np.eye(n)
    if controller is not None:
        _, _, J, drd_dq = arm.tip_state_derivatives(q, v)
        tq, tv = _chain(dtau_dy, J, drd_dq, nj)
        rhs[:nj, :n] += tq
        rhs[:nj, n : 2 * n] += tv
        if nz:
            rhs[:nj, 2 * n :] += dtau_dz
            zq, zv = _chain(dzd_dy, J, drd_dq, nj)
            A[2 * n :, :n], A[2 * n :, n : 2 * n], A[2 * n :, 2 * n :] = zq, zv, dzd_dz
    A[n : 2 * n, :] = np.linalg.solve(M, rhs)
    Bm = np.zeros((N, nj))
    Bm[n : 2 * n] = np.linalg.solve(M, arm.B)
    Cm = np.zeros((18 + n, N))
    Cm[:, : 2 * n] = output_matrix(arm, q, v, mu)
    return LinearSystem(
        A,
        Bm,
        Cm,
        np.zeros((Cm.shape[0], nj)),
        state_names(arm, controller),
        [f"tau:{j}" for j in arm.joint_names],
        output_names(arm),
        np.concatenate([q, v, z]),
        u0,
        t,
        mu,
        controller is not None,
    )


def closed_loop_rhs(arm: FlexibleArm, controller: Controller | None, t: float, x: np.ndarray, tau=None) -> np.ndarray:
    """f(t, x) of the (closed-loop) truth model, the function :func:`linearize` differentiates.

    Parameters
    ----------
    arm : FlexibleArm
    controller : Controller or None
        None: torque-driven by ``tau`` alone.
    t : float
    x : ndarray
        col{q, v, z}.
    tau : array_like (n_joints,), optional
        Extra joint torque (zero by default).

    Returns
    -------
    ndarray
        ẋ.
    """
    n, nj = arm.nq, arm.n_joints
    q, v, z = x[:n], x[n : 2 * n], x[2 * n :]
    u = np.zeros(nj) if tau is None else np.asarray(tau, dtype=float)
    zdot = np.zeros(0)
    if controller is not None:
        rho, rho_dot = arm.tip_state(q, v)
        tau_c, zdot = controller.output(t, Measurement(q[:nj].copy(), v[:nj].copy(), rho, rho_dot), z)
        u = u + np.asarray(tau_c, dtype=float)
    return np.concatenate([v, arm.forward_dynamics(q, v, u), np.asarray(zdot, dtype=float)])


def outputs(arm: FlexibleArm, q: np.ndarray, v: np.ndarray, mu: float) -> np.ndarray:
    """The output vector (ρ̇, ρ̇_μ, θ̇, q_e, ρ) at (q, v), the function whose Jacobian is C."""
    nj = arm.n_joints
    rho, rho_dot = arm.tip_state(q, v)
    _, Je = arm.tip_jacobians(q)
    rho_dot_mu = rho_dot - (1.0 - mu) * Je @ v[nj:]
    return np.concatenate([rho_dot, rho_dot_mu, v[:nj], q[nj:], rho])
