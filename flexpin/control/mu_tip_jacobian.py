"""The analytic Jacobian of the μ-tip laws in numpy: the reference the compiled kernel
(:func:`flexpin._kernels.mu_tip.mu_tip_jacobian`) is tested against.

Derivatives of the rigid Jacobians use the serial-chain identity
∂Ĵ_θ[:, j]/∂θ_k = ad(Ĵ_θ[:, j]) Ĵ_θ[:, k] for k > j (0 otherwise) and
∂J_θ/∂θ_k = P_t⁻¹ (∂Ĵ_θ/∂θ_k − Ṗ_t(F, J_θ[:, k]) J_θ); the rest is the chain rule through the
summary's steps 1–4 (eqs. 28–30, 25) with P_t of ρ_d.
"""

from __future__ import annotations

import numpy as np

from ..model.payload import cross_op, mass_matrix_from_params
from .base import Measurement
from .payload_regressor import _P_dot, _ad, _dPx_drho, _sk, cross_op_right, mass_times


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
    """
    tau, zdot, c, _ = ctrl._terms(t, y, z, True)
    (
        theta,
        theta_dot,
        rho,
        rho_dot,
        F,
        Jb,
        Pinv_F,
        e,
        e_dot,
        s,
        P_rho,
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
    ) = c
    Jt = Pinv_F @ Jb
    n = 6
    mu, Lam = ctrl.mu, ctrl._Lam
    I6 = np.eye(6)
    # ---- ∂Ĵ_θ/∂θ_k and ∂J_θ/∂θ_k
    dJb = np.zeros((n, 6, n))
    for k in range(n):
        for j in range(k):
            dJb[k][:, j] = _ad(Jb[:, j]) @ Jb[:, k]
    dJt = np.empty((n, 6, n))
    for k in range(n):
        dJt[k] = Pinv_F @ (dJb[k] - _P_dot(F, Jt[:, k]) @ Jt)
    ny = 4 * n
    sl_th, sl_thd, sl_r, sl_rd = slice(0, n), slice(n, 2 * n), slice(2 * n, 2 * n + 6), slice(2 * n + 6, ny)
    # ---- ρ̃_μ, ρ̃̇_μ, s_μ
    de = np.zeros((6, ny))
    de[:, sl_th] = (1.0 - mu) * Jt
    de[:, sl_r] = mu * I6
    dedot = np.zeros((6, ny))
    dedot[:, sl_th] = (1.0 - mu) * np.einsum("kij,j->ik", dJt, theta_dot)
    dedot[:, sl_thd] = (1.0 - mu) * Jt
    dedot[:, sl_rd] = mu * I6
    ds = dedot + Lam @ de
    # ---- ν_t, ν_r, ν̇_r
    dnu_t = np.zeros((6, ny))
    dnu_t[:, sl_r] = _dPx_drho(rho, rho_dot)
    dnu_t[:, sl_rd] = P_rho
    dnu_r = -P_r @ Lam @ de
    dnu_r_dot = -Pdot_r @ Lam @ de - P_r @ Lam @ dedot
    # ---- wrench w = W â = M̂ ν̇_r + ν_r^⊗ M̂ ν_t
    Mh = mass_matrix_from_params(a_hat)
    dw = Mh @ dnu_r_dot + cross_op_right(Mh @ nu_t) @ dnu_r + cross_op(nu_r) @ Mh @ dnu_t
    # ---- τ = Ĵ_θᵀ w − J_θᵀ K_d s
    dtau_dy = Jb.T @ dw - Jt.T @ ctrl._Kd @ ds
    dtau_dy[:, sl_th] += np.einsum("kij,i->jk", dJb, wrench) - np.einsum("kij,i->jk", dJt, Ks)
    dtau_dz = Jb.T @ W if ctrl.adaptive else np.zeros((n, 0))
    if not ctrl.adaptive:
        return dtau_dy, dtau_dz, np.zeros((0, ny)), np.zeros((0, 0))
    # ---- ż = −Γ Wᵀ u, u = P_t(ρ_d) s.  Wᵀu = Y(u)ᵀ ν̇_r + Y(g)ᵀ ν_t, g = (ν_r^⊗)ᵀ u
    g = cross_op(nu_r).T @ u
    du = P_r @ ds
    # ∂g/∂ν_r: (ν^⊗)ᵀ u = Q(u) ν with Q(u) = [[u2^×, u1^×], [0, u2^×]]
    Q = np.zeros((6, 6))
    Q[:3, :3] = Q[3:, 3:] = _sk(u[3:])
    Q[:3, 3:] = _sk(u[:3])
    dg = Q @ dnu_r + cross_op(nu_r).T @ du
    # Y(ν)ᵀ u = Y(u)ᵀ ν (M_t symmetric), so d(Y(ν̇_r)ᵀ u) = Y(u)ᵀ dν̇_r + Y(ν̇_r)ᵀ du
    dWtu = mass_times(u).T @ dnu_r_dot + mass_times(nu_r_dot).T @ du + mass_times(g).T @ dnu_t + mass_times(nu_t).T @ dg
    dzd_dy = -ctrl._Gam @ dWtu
    return dtau_dy, dtau_dz, dzd_dy, np.zeros((10, 10))
