"""The large-payload approximate model, eqs. (6)–(7), and the closed loop the paper analyses.

Eq. (6), the payload's rigid-body (Newton–Euler) equation in its own frame F_{N+1}::

    M_t ν̇_t + ν_t^⊗ M_t ν_t = Ĵ_θ^{-T} τ                                        (6)

(ν^⊗ = −ad_νᵀ, so (6) is exact for a payload carried by *massless* rigid links, τ = Ĵ_θᵀ f by
virtual work).  Eq. (7), the elastic coordinates with the tip clamped (ρ̇ ≡ 0)::

    M̂_ee(q) q̈_e + D_ee q̇_e + K_ee q_e = −Ĵ_eᵀ Ĵ_θ^{-T} τ + C_e(q, q̇_e) q̇_e          (7)

What appears where (derived for this module):

* Only the body wrench f ≜ Ĵ_θ^{-T} τ drives both equations, so both models here take f as the
  input; a joint torque is τ = Ĵ_θᵀ f.  The μ-tip laws' torque τ = Ĵ_θᵀ W â − J_θᵀ K_d s_μ is
  the wrench f = W â − P_t^{-T} K_d s_μ, because Ĵ_θ^{-T} J_θᵀ = P_t^{-T}; likewise
  J_θ^{-T} τ = P_tᵀ f, the "end-effector force" of the passivity statements.
* ρ̇ = P_t⁻¹(ρ) ν_t (eq. 3), and with the elastic part ρ̇_μ = ρ̇ − (1 − μ) J_e q̇_e (eq. 2),
  Ĵ_e = P_t J_e.

:class:`RigidPayloadModel` is eq. (6) alone for an arm given by its rigid kinematics (massless
links): the state is (θ, θ̇), ρ = F(θ), and any :class:`~flexpin.control.base.Controller` can be run
on it.  :class:`ElasticPayloadModel` is the small test system for eq. (7): constant M̂_ee, D_ee,
K_ee and a constant ρ-coordinate elastic Jacobian J_e (so ρ_μ is the exact integral of ρ̇_μ and
C_e = 0 satisfies the skew-symmetry of 2C_e + dM̂_ee/dt).  :func:`analysis_closed_loop` runs it
under the adaptive law *exactly as analysed in §3* — ν_r of eq. (13) with P_t(ρ), q_ed of eq.
(10), ρ_μd of eq. (11), adaptation (25) with P_t(ρ) — and returns the Lyapunov function V of eq.
(26), its predicted rate −s_μᵀ K_d s_μ − (1 − μ) q̃̇_eᵀ D_ee q̃̇_e, and the passivity integral
∫ s_μᵀ (J_θ^{-T} τ̃) dt of Lemma 1.  Note that q_ed is driven by τ_d of eq. (15), which contains
the *true* a: it is an analysis signal (available here because we simulate the model), which the
implementable summary law removes by setting ρ_μd ≈ ρ_d.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from .._checks import matrix, positive, vector
from ..errors import InputError
from ..model.kinematics import RigidKinematics, rho_from_se3
from ..model.payload import Payload, cross_op
from .base import Controller, Measurement
from .payload_regressor import _P, _P_dot, _P_inv, _regressor

__all__ = [
    "payload_acceleration",
    "elastic_acceleration",
    "RigidPayloadModel",
    "ElasticPayloadModel",
    "analysis_closed_loop",
]


def payload_acceleration(M_t: np.ndarray, nu_t: np.ndarray, wrench: np.ndarray) -> np.ndarray:
    """ν̇_t of eq. (6): M_t ν̇_t = f − ν_t^⊗ M_t ν_t, for the body wrench f = Ĵ_θ^{-T} τ.

    Parameters
    ----------
    M_t : ndarray (6, 6)
        Payload mass matrix about the end-effector origin (eq. 5).
    nu_t : ndarray (6,)
        Body twist col{v_t, ω_t} (m/s, rad/s).
    wrench : ndarray (6,)
        f = col{force, moment} in F_{N+1} (N, N m).
    """
    return np.linalg.solve(M_t, wrench - cross_op(nu_t) @ (M_t @ nu_t))


def elastic_acceleration(
    M_ee_hat: np.ndarray,
    D_ee: np.ndarray,
    K_ee: np.ndarray,
    J_e_hat: np.ndarray,
    q_e: np.ndarray,
    q_e_dot: np.ndarray,
    wrench: np.ndarray,
    C_e: np.ndarray | None = None,
) -> np.ndarray:
    """q̈_e of eq. (7): M̂_ee q̈_e = −Ĵ_eᵀ f − D_ee q̇_e − K_ee q_e + C_e q̇_e, f = Ĵ_θ^{-T} τ."""
    rhs = -J_e_hat.T @ wrench - D_ee @ q_e_dot - K_ee @ q_e
    if C_e is not None:
        rhs = rhs + C_e @ q_e_dot
    from scipy.linalg import cho_factor, cho_solve  # (imported on use: scipy.linalg costs 0.25 s)

    return cho_solve(cho_factor(M_ee_hat), rhs)


# ============================================================================ rigid, eq. (6)
class RigidPayloadModel:
    """Eq. (6) for an arm of massless rigid links carrying a payload (the approximate model
    without elastic coordinates).

    Parameters
    ----------
    kinematics : RigidKinematics or FlexibleArm
        Rigid kinematics (``arm.rigid``); F(θ), Ĵ_θ(θ) = body Jacobian.
    payload : Payload
    """

    def __init__(self, kinematics, payload: Payload):
        kin = getattr(kinematics, "rigid", kinematics)
        if not isinstance(kin, RigidKinematics):
            raise InputError(f"kinematics: expected a RigidKinematics, got {type(kinematics).__name__}")
        if not isinstance(payload, Payload):
            raise InputError(f"payload: expected a flexpin.Payload, got {type(payload).__name__}")
        self.kinematics = kin
        self.payload = payload
        self.M_t = payload.M_t
        self.n = kin.n
        self._m = kin.model
        self._d = pin.Data(kin.model)
        self._ee = kin.ee_id

    def _kin(self, theta, theta_dot):
        m, d = self._m, self._d
        pin.forwardKinematics(m, d, theta, theta_dot, np.zeros(self.n))
        pin.updateFramePlacements(m, d)
        rho = rho_from_se3(d.oMf[self._ee])
        pin.computeJointJacobians(m, d, theta)
        Jb = pin.getFrameJacobian(m, d, self._ee, pin.LOCAL).copy()
        bias = pin.getFrameAcceleration(m, d, self._ee, pin.LOCAL).vector.copy()  # J̇b θ̇
        return rho, Jb, bias

    def measurement(self, theta, theta_dot) -> Measurement:
        """θ, θ̇, ρ = F(θ), ρ̇ = J_θ θ̇ (the rigid tip)."""
        rho, Jb, _ = self._kin(theta, theta_dot)
        return Measurement(np.array(theta, float), np.array(theta_dot, float), rho, _P_inv(rho) @ Jb @ theta_dot)

    def forward_dynamics(self, theta, theta_dot, tau) -> np.ndarray:
        """θ̈ from eq. (6): f = Ĵ_θ^{-T} τ, ν̇_t = payload_acceleration, θ̈ = Ĵ_θ⁻¹ (ν̇_t − J̇ θ̇)."""
        _, Jb, bias = self._kin(theta, theta_dot)
        f = np.linalg.solve(Jb.T, tau)
        nu_dot = payload_acceleration(self.M_t, Jb @ theta_dot, f)
        return np.linalg.solve(Jb, nu_dot - bias)

    def simulate(
        self,
        controller: Controller,
        t_final: float,
        theta0=None,
        theta_dot0=None,
        dt_out: float = 0.01,
        rtol: float = 1e-9,
        atol: float = 1e-11,
    ) -> dict:
        """Integrate the closed loop (explicit DOP853; this model is not stiff).

        Returns
        -------
        dict with t, theta, theta_dot, z (controller states) and tau, one row per output time.
        """
        t_final = positive(t_final, "t_final")
        n = self.n
        th0 = np.zeros(n) if theta0 is None else vector(theta0, n, "theta0")
        thd0 = np.zeros(n) if theta_dot0 is None else vector(theta_dot0, n, "theta_dot0")
        x0 = np.concatenate([th0, thd0, controller.initial_state()])

        def f(t, x):
            th, thd, z = x[:n], x[n : 2 * n], x[2 * n :]
            tau, zd = controller.output(t, self.measurement(th, thd), z)
            return np.concatenate([thd, self.forward_dynamics(th, thd, tau), zd])

        t_out = np.linspace(0.0, t_final, int(round(t_final / dt_out)) + 1)
        from scipy.integrate import solve_ivp  # (imported on use: 0.4 s)

        sol = solve_ivp(f, (0.0, t_final), x0, method="DOP853", t_eval=t_out, rtol=rtol, atol=atol)
        if not sol.success:
            raise RuntimeError(f"approximate-model integration failed: {sol.message}")
        X = sol.y.T
        taus = [controller.output(t, self.measurement(x[:n], x[n : 2 * n]), x[2 * n :])[0] for t, x in zip(sol.t, X)]
        return dict(t=sol.t, theta=X[:, :n], theta_dot=X[:, n : 2 * n], z=X[:, 2 * n :], tau=np.array(taus))


# ============================================================================ elastic test system
@dataclass(frozen=True)
class ElasticPayloadModel:
    """A small test system of eqs. (6)–(7): payload + elastic coordinates, body-wrench input.

    Attributes
    ----------
    payload : Payload
    M_ee_hat, D_ee, K_ee : ndarray (n_e, n_e)
        Constant, symmetric; M̂_ee, K_ee positive definite, D_ee positive semi-definite.
    J_e : ndarray (6, n_e)
        Constant elastic Jacobian in ρ-coordinates (ρ̇ = J_θ θ̇ + J_e q̇_e); Ĵ_e = P_t(ρ) J_e.

    Notes
    -----
    State x = col{ρ, ν_t, q_e, q̇_e}; ρ̇ = P_t⁻¹(ρ) ν_t, eq. (6) for ν̇_t, eq. (7) with C_e = 0.
    """

    payload: Payload
    M_ee_hat: np.ndarray
    D_ee: np.ndarray
    K_ee: np.ndarray
    J_e: np.ndarray

    def __post_init__(self):
        ne = np.asarray(self.K_ee).shape[0]
        for name in ("M_ee_hat", "D_ee", "K_ee"):
            a = matrix(getattr(self, name), (ne, ne), name)
            if not np.allclose(a, a.T):
                raise InputError(f"{name}: must be symmetric")
            object.__setattr__(self, name, a)
        object.__setattr__(self, "J_e", matrix(self.J_e, (6, ne), "J_e"))
        if np.linalg.eigvalsh(self.M_ee_hat).min() <= 0 or np.linalg.eigvalsh(self.K_ee).min() <= 0:
            raise InputError("M_ee_hat, K_ee: must be positive definite")
        if np.linalg.eigvalsh(self.D_ee).min() < -1e-12:
            raise InputError("D_ee: must be positive semi-definite")

    @property
    def n_e(self) -> int:
        """Number of elastic coordinates."""
        return self.K_ee.shape[0]

    def rhs(self, x: np.ndarray, wrench: np.ndarray) -> np.ndarray:
        """ẋ for state x = col{ρ, ν_t, q_e, q̇_e} under the body wrench f."""
        ne = self.n_e
        rho, nu, qe, qed = x[:6], x[6:12], x[12 : 12 + ne], x[12 + ne : 12 + 2 * ne]
        J_e_hat = _P(rho) @ self.J_e
        return np.concatenate(
            [
                _P_inv(rho) @ nu,
                payload_acceleration(self.payload.M_t, nu, wrench),
                qed,
                elastic_acceleration(self.M_ee_hat, self.D_ee, self.K_ee, J_e_hat, qe, qed, wrench),
            ]
        )


def analysis_closed_loop(
    model: ElasticPayloadModel,
    trajectory,
    gains,
    t_final: float,
    *,
    a_hat0=None,
    rho0=None,
    nu0=None,
    dt_out: float = 0.01,
    rtol: float = 1e-10,
    atol: float = 1e-10,
) -> dict:
    """The adaptive law of §3 on :class:`ElasticPayloadModel`, with the analysis signals.

    Controller (on the wrench level, f = Ĵ_θ^{-T} τ)::

        ρ̃_μ = ρ̃ − (1 − μ) J_e q̃_e,   ρ̃̇_μ = ρ̃̇ − (1 − μ) J_e q̃̇_e,   q̃_e = q_e − q_ed   (11)–(12)
        s_μ = ρ̃̇_μ + Λ ρ̃_μ,  ν_r = P_t(ρ)[ρ̇_d − Λ ρ̃_μ],  ν̇_r = d/dt ν_r                   (13)–(14)
        f = W(ν̇_r, ν_r, ν_t) â − P_t^{-T} K_d s_μ,   â̇ = −Γ Wᵀ P_t(ρ) s_μ                  (24)–(25)
        q_ed: M̂_ee q̈_ed + D_ee q̇_ed + K_ee q_ed = −Ĵ_eᵀ W a   (τ_d of eq. 15, true a)       (10)

    Parameters
    ----------
    model : ElasticPayloadModel
    trajectory : callable
        ``trajectory(t)`` with ``rho``, ``rho_dot``, ``rho_ddot``.
    gains : flexpin.control.PaperGains
        Λ, K_d, Γ, μ (μ < 1 for the elastic storage term to be positive).
    t_final : float
    a_hat0 : array_like (10,), optional
        â(0), zero by default.
    rho0, nu0 : array_like (6,), optional
        Initial tip pose and twist (default ρ_d(0) and 0).

    Returns
    -------
    dict
        t; V (eq. 26); V_dot_predicted = −s_μᵀ K_d s_μ − (1 − μ) q̃̇_eᵀ D_ee q̃̇_e; dissipated =
        ∫ −V̇_predicted dt; passivity = ∫ s_μᵀ (J_θ^{-T} τ̃) dt; storage = 𝒮_μ (eq. 18);
        elastic_dissipated = ∫ (1 − μ) q̃̇_eᵀ D_ee q̃̇_e dt (so that, by eq. 19,
        passivity = storage − storage[0] + elastic_dissipated); rho_tilde, s_mu, a_hat, q_e.
    """
    t_final = positive(t_final, "t_final")
    ne = model.n_e
    M_t = model.payload.M_t
    a_true = model.payload.params
    mu, Lam, Kd, Gam = gains.mu, gains.Lambda, gains.K_d, gains.Gamma
    Gam_inv = np.linalg.inv(Gam)
    J_e = model.J_e
    from scipy.linalg import cho_factor, cho_solve  # (imported on use: scipy.linalg costs 0.25 s)

    Mc = cho_factor(model.M_ee_hat)
    d0 = trajectory(0.0)
    rho0 = np.array(d0.rho, float) if rho0 is None else vector(rho0, 6, "rho0")
    nu0 = np.zeros(6) if nu0 is None else vector(nu0, 6, "nu0")
    a0 = np.zeros(10) if a_hat0 is None else vector(a_hat0, 10, "a_hat0")
    # x = [ρ, ν_t, q_e, q̇_e, â, q_ed, q̇_ed, ∫dissipation, ∫passivity, ∫elastic dissipation]
    i_r, i_n, i_q, i_qd = slice(0, 6), slice(6, 12), slice(12, 12 + ne), slice(12 + ne, 12 + 2 * ne)
    o = 12 + 2 * ne
    i_a, i_qD, i_qDd = slice(o, o + 10), slice(o + 10, o + 10 + ne), slice(o + 10 + ne, o + 10 + 2 * ne)
    i_diss, i_pass, i_edis = o + 10 + 2 * ne, o + 11 + 2 * ne, o + 12 + 2 * ne

    def signals(t, x):
        d = trajectory(t)
        rho, nu, qe, qed = x[i_r], x[i_n], x[i_q], x[i_qd]
        a_hat, qD, qDd = x[i_a], x[i_qD], x[i_qDd]
        P, Pinv = _P(rho), _P_inv(rho)
        rho_dot = Pinv @ nu
        qt, qtd = qe - qD, qed - qDd
        e = (rho - d.rho) - (1.0 - mu) * J_e @ qt
        e_dot = (rho_dot - d.rho_dot) - (1.0 - mu) * J_e @ qtd
        s = e_dot + Lam @ e
        xr = d.rho_dot - Lam @ e
        nu_r = P @ xr
        nu_r_dot = _P_dot(rho, rho_dot) @ xr + P @ (d.rho_ddot - Lam @ e_dot)
        W = _regressor(nu_r_dot, nu_r, nu)
        f = W @ a_hat - Pinv.T @ (Kd @ s)
        f_d = W @ a_true
        return dict(
            rho=rho,
            nu=nu,
            qe=qe,
            qed=qed,
            a_hat=a_hat,
            qD=qD,
            qDd=qDd,
            P=P,
            s=s,
            e=e,
            nu_r=nu_r,
            W=W,
            f=f,
            f_d=f_d,
            qt=qt,
            qtd=qtd,
            rho_tilde=rho - d.rho,
        )

    def rhs(t, x):
        g = signals(t, x)
        P, s, W, f, f_d = g["P"], g["s"], g["W"], g["f"], g["f_d"]
        J_e_hat = P @ J_e
        dx = np.empty_like(x)
        dx[:o] = model.rhs(x[:o], f)
        dx[i_a] = -Gam @ (W.T @ (P @ s))
        dx[i_qD] = g["qDd"]
        dx[i_qDd] = cho_solve(Mc, -J_e_hat.T @ f_d - model.D_ee @ g["qDd"] - model.K_ee @ g["qD"])
        qtd = g["qtd"]
        dx[i_edis] = (1.0 - mu) * qtd @ model.D_ee @ qtd
        dx[i_diss] = s @ Kd @ s + dx[i_edis]
        dx[i_pass] = s @ (P.T @ (f - f_d))  # s_μᵀ J_θ^{-T} τ̃ = s_μᵀ P_tᵀ f̃
        return dx

    x0 = np.concatenate([rho0, nu0, np.zeros(2 * ne), a0, np.zeros(2 * ne), [0.0, 0.0, 0.0]])
    t_out = np.linspace(0.0, t_final, int(round(t_final / dt_out)) + 1)
    from scipy.integrate import solve_ivp  # (imported on use: 0.4 s)

    sol = solve_ivp(rhs, (0.0, t_final), x0, method="DOP853", t_eval=t_out, rtol=rtol, atol=atol)
    if not sol.success:
        raise RuntimeError(f"approximate-model integration failed: {sol.message}")
    V, S_mu, Vdot, rt, ss, ah = [], [], [], [], [], []
    for t, x in zip(sol.t, sol.y.T):
        g = signals(t, x)
        nu_r_tilde = g["nu"] - g["nu_r"]
        qt, qtd = g["qt"], g["qtd"]
        storage = 0.5 * nu_r_tilde @ M_t @ nu_r_tilde + 0.5 * (1.0 - mu) * (
            qtd @ model.M_ee_hat @ qtd + qt @ model.K_ee @ qt
        )
        at = g["a_hat"] - a_true
        S_mu.append(storage)
        V.append(storage + 0.5 * at @ Gam_inv @ at)
        Vdot.append(-(g["s"] @ Kd @ g["s"]) - (1.0 - mu) * qtd @ model.D_ee @ qtd)
        rt.append(g["rho_tilde"])
        ss.append(g["s"])
        ah.append(g["a_hat"])
    return dict(
        t=sol.t,
        V=np.array(V),
        storage=np.array(S_mu),
        V_dot_predicted=np.array(Vdot),
        dissipated=sol.y[i_diss],
        passivity=sol.y[i_pass],
        elastic_dissipated=sol.y[i_edis],
        rho_tilde=np.array(rt),
        s_mu=np.array(ss),
        a_hat=np.array(ah),
        q_e=sol.y[i_q].T,
    )


def rigid_lyapunov(model: RigidPayloadModel, controller, run: dict) -> dict:
    """V = ½ ν̃_rᵀ M_t ν̃_r + ½ ãᵀ Γ⁻¹ ã and −s_μᵀ K_d s_μ along a :meth:`RigidPayloadModel.simulate` run.

    Valid as a Lyapunov function (eq. 26 with no elastic part) for μ = 1 and the analysed law
    (``P_t_of="rho"``), where ν̃_r = ν_t − ν_r = P_t(ρ) s_μ.
    """
    a = model.payload.params
    Gi = np.linalg.inv(controller.gains.Gamma)
    V, Vd = [], []
    for t, th, thd, z in zip(run["t"], run["theta"], run["theta_dot"], run["z"]):
        y = model.measurement(th, thd)
        tm = controller.terms(t, y, z)
        nrt = tm.nu_t - tm.nu_r
        at = tm.a_hat - a
        V.append(0.5 * nrt @ model.M_t @ nrt + 0.5 * at @ Gi @ at)
        Vd.append(-(tm.s_mu @ controller.gains.K_d @ tm.s_mu))
    return dict(V=np.array(V), V_dot_predicted=np.array(Vd))
