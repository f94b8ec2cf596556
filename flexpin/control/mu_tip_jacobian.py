"""The analytic Jacobian of the μ-tip laws in numpy: the reference the compiled kernel
(:func:`flexpin._kernels.mu_tip.mu_tip_jacobian`) is tested against.

Derivatives of the rigid Jacobians use the serial-chain identity
∂Ĵ_θ[:, j]/∂θ_k = ad(Ĵ_θ[:, j]) Ĵ_θ[:, k] for k > j (0 otherwise) and
∂J_θ/∂θ_k = P_t⁻¹ (∂Ĵ_θ/∂θ_k − Ṗ_t(F, J_θ[:, k]) J_θ), for all k at once
(:func:`rigid_jacobian_derivatives`); the rest is the chain rule through the summary's steps 1–4
(eqs. 28–30, 25) with P_t of ρ_d.
"""

from __future__ import annotations

import math

import numpy as np

from ..model.payload import cross_op
from .base import DT_REL, Measurement
from .payload_regressor import _C_S, _dPx_drho, _sk, cross_op_right, mass_times


_I6 = np.eye(6)

#: [k, 0, j] = 1 for j < k: the joints k that move column j of the rigid Jacobian, by chain length
_LATER = {n: np.tri(n, n, -1)[:, None, :] for n in range(1, 13)}


def _skews(w) -> np.ndarray:
    """The cross-product matrices of the rows of w (m×3): an array (m, 3, 3)."""
    X = np.zeros((w.shape[0], 3, 3))
    X[:, 0, 1], X[:, 0, 2], X[:, 1, 2] = -w[:, 2], w[:, 1], -w[:, 0]
    X[:, 1, 0], X[:, 2, 0], X[:, 2, 1] = w[:, 2], -w[:, 1], w[:, 0]
    return X


def _dS_dpsi(psi) -> tuple[np.ndarray, np.ndarray]:
    """∂S/∂ψ1 and ∂S/∂ψ2 (S does not depend on ψ3): Ṡ(ψ, ψ̇) = ψ̇1 ∂S/∂ψ1 + ψ̇2 ∂S/∂ψ2."""
    p1, p2 = psi[:2].tolist()
    c1, s1 = math.cos(p1), math.sin(p1)
    c2, s2 = math.cos(p2), math.sin(p2)
    A1 = np.array([[0.0, 0.0, 0.0], [0.0, -s1, c1 * c2], [0.0, -c1, -s1 * c2]])
    A2 = np.array([[0.0, 0.0, -c2], [0.0, 0.0, -s1 * s2], [0.0, 0.0, -c1 * s2]])
    return A1, A2


def rigid_jacobian_derivatives(Jb, R_F, Sinv_F, psi_F) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """J_θ, ∂Ĵ_θ/∂θ_k and ∂J_θ/∂θ_k of a serial chain of one-dof joints, all k at once.

    Parameters
    ----------
    Jb : ndarray (6, n)
        Ĵ_θ(θ, 0), the rigid body (LOCAL) Jacobian, columns ξ_j = col{v̂_j, ω̂_j}.
    R_F, Sinv_F : ndarray (3, 3)
        The blocks of P_t⁻¹(F(θ)) = diag{R, S⁻¹(ψ)}.
    psi_F : ndarray (3,)
        The 3-2-1 angles of F(θ).

    Returns
    -------
    J_theta : ndarray (6, n)
        P_t⁻¹(F) Ĵ_θ.
    dJb, dJt : ndarray (n, 6, n)
        ``dJb[k] = ∂Ĵ_θ/∂θ_k``, ``dJt[k] = ∂J_θ/∂θ_k``.

    Notes
    -----
    ∂Ĵ_θ[:, j]/∂θ_k = ad(ξ_j) ξ_k = col{ω̂_j × v̂_k + v̂_j × ω̂_k, ω̂_j × ω̂_k} for k > j, 0
    otherwise; ∂J_θ/∂θ_k = P_t⁻¹ (∂Ĵ_θ/∂θ_k − Ṗ_t(F, J_θ[:, k]) J_θ) with, since S J_θ's ω rows
    are Ĵ_θ's and C R = 1, Ṗ_t(F, J_θ[:, k]) J_θ[:, j] = col{−ω̂_k × v̂_j,
    (J_θ[3, k] ∂S/∂ψ1 + J_θ[4, k] ∂S/∂ψ2) S⁻¹ ω̂_j}.  The pairwise cross products are three
    batched products of cross-product matrices; X[j, :, k] below is a product of ξ_j and ξ_k.
    """
    n = Jb.shape[1]
    Jv, Jw = Jb[:3], Jb[3:]
    J_theta = np.concatenate((R_F.dot(Jv), Sinv_F.dot(Jw)))
    X = _skews(Jb.T.reshape(2 * n, 3))  # rows v̂_0, ω̂_0, v̂_1, …
    Vx, Wx = X[0::2], X[1::2]
    w_x_v = np.matmul(Wx, Jv)  # [j, :, k] = ω̂_j × v̂_k
    v_x_w = np.matmul(Vx, Jw)  # [j, :, k] = v̂_j × ω̂_k
    w_x_w = np.matmul(Wx, Jw)  # [j, :, k] = ω̂_j × ω̂_k
    later = _LATER[n] if n in _LATER else np.tri(n, n, -1)[:, None, :]  # [k, :, j] = 1 for j < k
    dJb = np.concatenate((w_x_v + v_x_w, w_x_w), axis=1).transpose(2, 1, 0) * later
    A1, A2 = _dS_dpsi(psi_F)
    G1, G2 = A1.dot(Sinv_F).dot(Jw), A2.dot(Sinv_F).dot(Jw)  # (3, n)
    q_top = dJb[:, :3, :] - v_x_w.transpose(2, 1, 0)  # + ω̂_k × v̂_j
    q_bot = dJb[:, 3:, :] - J_theta[3][:, None, None] * G1 - J_theta[4][:, None, None] * G2
    dJt = np.concatenate((np.matmul(R_F, q_top), np.matmul(Sinv_F, q_bot)), axis=1)
    return J_theta, dJb, dJt


def jacobian_numpy(ctrl, t: float, y: Measurement, z: np.ndarray):
    """(∂τ/∂y, ∂τ/∂z, ∂ż/∂y, ∂ż/∂z) of a μ-tip law (P_t of ρ_d, the hat on the feed-forward), y = col{θ, θ̇, ρ, ρ̇}.

    Parameters
    ----------
    ctrl : MuTipController
    t : float
    y : Measurement
    z : ndarray
        The law's states (â for the adaptive law).

    Returns
    -------
    tuple of ndarray
        The four pieces, then (∂τ/∂t, ∂ż/∂t) by a forward difference in t of the terms that depend
        on t (steps ``DT_REL``·max(1, |t|)).
    """
    tau, zdot, c, _ = ctrl._terms_at_last(t, y, z, ctrl.adaptive)  # (W, eq. 9: for ∂τ/∂â only)
    (
        theta,
        theta_dot,
        rho,
        rho_dot,
        F,
        Jb,
        (R_F, Sinv_F),
        e,
        e_dot,
        s,
        _,
        P_r,
        Pdot_r,
        x,
        nu_t,
        nu_r,
        nu_r_dot,
        a_hat,
        W,
        wrench,
        Ks,
        u,
        measured,
    ) = c
    n = 6
    mu, Lam = ctrl.mu, ctrl._Lam
    Jt, dJb, dJt = rigid_jacobian_derivatives(Jb, R_F, Sinv_F, F[3:])
    ny = 4 * n
    sl_th, sl_thd, sl_r, sl_rd = slice(0, n), slice(n, 2 * n), slice(2 * n, 2 * n + 6), slice(2 * n + 6, ny)
    # ---- ρ̃_μ, ρ̃̇_μ, s_μ
    de = np.zeros((6, ny))
    de[:, sl_th] = (1.0 - mu) * Jt
    de[:, sl_r] = mu * _I6
    dedot = np.zeros((6, ny))
    dedot[:, sl_th] = (1.0 - mu) * dJt.dot(theta_dot).T
    dedot[:, sl_thd] = (1.0 - mu) * Jt
    dedot[:, sl_rd] = mu * _I6
    ds = dedot + Lam.dot(de)
    # ---- ν_t, ν_r, ν̇_r
    C_rho, S_rho = _C_S(rho[3:])  # P_t(ρ) = diag{C, S}
    dnu_t = np.zeros((6, ny))
    dnu_t[:, sl_r] = _dPx_drho(rho, rho_dot, C_rho, S_rho)
    dnu_t[:3, 2 * n + 6 : 2 * n + 9] = C_rho
    dnu_t[3:, 2 * n + 9 :] = S_rho
    PL = P_r.dot(Lam)
    dnu_r = -PL.dot(de)
    dnu_r_dot = -Pdot_r.dot(Lam).dot(de) - PL.dot(dedot)
    # ---- wrench w = W â = M̂ ν̇_r + ν_r^⊗ M̂ ν_t
    Mh = ctrl._M_t_of(a_hat)
    dw = Mh.dot(dnu_r_dot) + cross_op_right(Mh.dot(nu_t)).dot(dnu_r) + cross_op(nu_r).dot(Mh).dot(dnu_t)
    # ---- τ = Ĵ_θᵀ w − J_θᵀ K_d s
    dtau_dy = Jb.T.dot(dw) - Jt.T.dot(ctrl._Kd).dot(ds)
    dtau_dy[:, sl_th] += (wrench.dot(dJb) - Ks.dot(dJt)).T
    dtau_dz = Jb.T.dot(W) if ctrl.adaptive else np.zeros((n, 0))
    # ---- ∂/∂t (through ρ_d, ρ̇_d, ρ̈_d only): a forward difference of the terms that depend on t,
    # with the measurement's terms kept (the step of the integrator's own difference)
    dt = DT_REL * max(1.0, abs(t))
    tau1, zdot1, _, _ = ctrl._terms(t + dt, y, z, False, measured)
    dtau_dt, dzd_dt = (tau1 - tau) / dt, (zdot1 - zdot) / dt
    if not ctrl.adaptive:
        return dtau_dy, dtau_dz, np.zeros((0, ny)), np.zeros((0, 0)), dtau_dt, dzd_dt
    # ---- ż = −Γ Wᵀ u, u = P_t(ρ_d) s.  Wᵀu = Y(u)ᵀ ν̇_r + Y(g)ᵀ ν_t, g = (ν_r^⊗)ᵀ u
    g = cross_op(nu_r).T.dot(u)
    du = P_r.dot(ds)
    # ∂g/∂ν_r: (ν^⊗)ᵀ u = Q(u) ν with Q(u) = [[u2^×, u1^×], [0, u2^×]]
    Q = np.zeros((6, 6))
    Q[:3, :3] = Q[3:, 3:] = _sk(u[3:])
    Q[:3, 3:] = _sk(u[:3])
    dg = Q.dot(dnu_r) + cross_op(nu_r).T.dot(du)
    # Y(ν)ᵀ u = Y(u)ᵀ ν (M_t symmetric), so d(Y(ν̇_r)ᵀ u) = Y(u)ᵀ dν̇_r + Y(ν̇_r)ᵀ du
    dWtu = (
        mass_times(u).T.dot(dnu_r_dot)
        + mass_times(nu_r_dot).T.dot(du)
        + mass_times(g).T.dot(dnu_t)
        + mass_times(nu_t).T.dot(dg)
    )
    dzd_dy = -ctrl._Gam.dot(dWtu)
    return dtau_dy, dtau_dz, dzd_dy, np.zeros((10, 10)), dtau_dt, dzd_dt
