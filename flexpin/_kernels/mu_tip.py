"""Numba kernels of the μ-tip controllers' hot path (:class:`flexpin.control.MuTipController`).

:meth:`MuTipController.output` and :meth:`MuTipController.jacobian` are called ~10⁴ times per
closed-loop run; written with numpy they spend almost all their time in the overhead of dozens
of 6×6 operations.  This module does the same arithmetic in ``@njit(cache=True)`` functions,
term by term as :meth:`MuTipController._terms` / ``_jacobian_numpy`` (the reference numpy code,
which the tests compare against), for the default configuration only: P_t(ρ) → P_t(ρ_d) in
ν_r, ν̇_r and the adaptation law (``P_t_of="rho_d"``), and the hat on the feed-forward Jacobian
(``eq30="hat_on_feedforward"``).  See :mod:`flexpin.control` for the equations.

The Pinocchio calls stay in Python: the kernels take the end-effector placement (p, R) and
the rigid body (LOCAL) Jacobian Ĵ_θ(θ, 0) of the 6-dof chain, plus the desired trajectory
(ρ_d, ρ̇_d, ρ̈_d, P_t(ρ_d), Ṗ_t(ρ_d, ρ̇_d)).  Measurement vector y = col{θ, θ̇, ρ, ρ̇} (24).

This module imports numba; :mod:`flexpin.control` imports it lazily (first controller built),
so that ``import flexpin`` does not pay for numba.  Compiled code is cached on disk
(``__pycache__``) and reused by later processes: compiling takes ~8 s once (cold cache),
loading it ~30 ms.  The entry points see a single argument type signature — every array
C-contiguous and writeable except R (Pinocchio's, Fortran-ordered) — so nothing recompiles
mid-run.
"""

from __future__ import annotations

import math

import numpy as np

from .calls import unowned
from .tip_algebra import (
    _jit,
    _gemm,
    _gemm_t,
    _gemv,
    _gemv_t,
    _mm,
    _mtm,
    _mv,
    _mtv,
    _skew_into,
    _set_block,
    rho_of_placement,
    P_t,
    P_t_inv,
    P_t_dot,
    dPx_drho,
    _wrap_angle,
    M_apply,
    cross_apply,
    crossT_apply,
    Yt_apply,
    mass_times,
    cross_op,
    cross_op_right,
    mass_matrix,
    regressor,
)


__all__ = ["mu_tip_output", "mu_tip_jacobian", "desired_P"]


#: number of joints (the law needs a square, invertible J_θ) and size of y = col{θ, θ̇, ρ, ρ̇}
N = 6
NY = 4 * N
_TH, _THD, _R, _RD = 0, N, 2 * N, 2 * N + 6  # column offsets of θ, θ̇, ρ, ρ̇ in ∂/∂y


@_jit
def desired_P(rho_d, rho_dot_d):
    """(P_t(ρ_d), Ṗ_t(ρ_d, ρ̇_d)) of the desired trajectory at one time."""
    rho_d, rho_dot_d = unowned((rho_d, rho_dot_d))
    return P_t(rho_d), P_t_dot(rho_d, rho_dot_d)


# ============================================================================ the law
@_jit
def mu_tip_errors(theta_dot, rho, rho_dot, F, Pinv_F, Jb, rho_d, rho_dot_d, mu):
    """ρ̃_μ and ρ̃̇_μ of eqs. (28)–(29), the angles wrapped if any |ρ̃_μ[3:]| > π."""
    # the arguments seen as borrowed (the caller keeps them alive; none is returned), as in the
    # kernels below: no atomic reference counts where they are passed on
    theta_dot, rho, rho_dot, F, Pinv_F, Jb, rho_d, rho_dot_d = unowned(
        (theta_dot, rho, rho_dot, F, Pinv_F, Jb, rho_d, rho_dot_d)
    )
    e = np.empty(6)
    for i in range(6):
        e[i] = mu * rho[i] + (1.0 - mu) * F[i] - rho_d[i]
    if abs(e[3]) > math.pi or abs(e[4]) > math.pi or abs(e[5]) > math.pi:
        for i in range(6):
            a, b = rho[i] - rho_d[i], F[i] - rho_d[i]
            if i >= 3:
                a, b = _wrap_angle(a), _wrap_angle(b)
            e[i] = mu * a + (1.0 - mu) * b
    rho_dot_F = _mv(Pinv_F, _mv(Jb, theta_dot))  # J_θ(θ, 0) θ̇
    e_dot = np.empty(6)
    for i in range(6):
        e_dot[i] = mu * rho_dot[i] + (1.0 - mu) * rho_dot_F[i] - rho_dot_d[i]
    return e, e_dot


@_jit
def mu_tip_terms(
    theta_dot,
    rho,
    rho_dot,
    p,
    R,
    Jb,
    rho_d,
    rho_dot_d,
    rho_ddot_d,
    P_d,
    Pdot_d,
    mu,
    Lam,
    Kd,
    a_hat,
    zero_ff,
    as_printed=False,
):
    """The summary's quantities at one instant (P_t of ρ_d, as in the summary).

    ``as_printed``: eq. (30) with the typography of the paper, τ = J_θᵀ W â − Ĵ_θᵀ K_d s_μ
    (the diagnostic); otherwise τ = Ĵ_θᵀ W â − J_θᵀ K_d s_μ.

    Returns
    -------
    tuple
        (F, P_t⁻¹(F), ρ̃_μ, ρ̃̇_μ, s_μ, P_t(ρ), ν_t, ν_r, ν̇_r, w = W â, K_d s_μ, τ).
    """
    theta_dot, rho, rho_dot, p, R, Jb, rho_d, rho_dot_d, rho_ddot_d, P_d, Pdot_d, Lam, Kd, a_hat = unowned(
        (theta_dot, rho, rho_dot, p, R, Jb, rho_d, rho_dot_d, rho_ddot_d, P_d, Pdot_d, Lam, Kd, a_hat)
    )
    F = rho_of_placement(p, R)
    Pinv_F = P_t_inv(F)
    e, e_dot = mu_tip_errors(theta_dot, rho, rho_dot, F, Pinv_F, Jb, rho_d, rho_dot_d, mu)
    s_mu = e_dot.copy()
    _gemv(s_mu, Lam, e, 1.0)  # s_μ = ρ̃̇_μ + Λ ρ̃_μ     (14)
    P_rho = P_t(rho)
    nu_t = _mv(P_rho, rho_dot)  # ν_t = P_t(ρ) ρ̇      (3)
    x = rho_dot_d.copy()
    _gemv(x, Lam, e, -1.0)  # x = ρ̇_d − Λ ρ̃_μ
    nu_r = _mv(P_d, x)  # (13), ρ → ρ_d
    xd = rho_ddot_d.copy()
    _gemv(xd, Lam, e_dot, -1.0)  # ρ̈_d − Λ ρ̃̇_μ
    nu_r_dot = _mv(Pdot_d, x)  # Ṗ_t P_t⁻¹ ν_r = Ṗ_t x
    _gemv(nu_r_dot, P_d, xd, 1.0)
    if zero_ff:
        wrench = np.zeros(6)
    else:  # W â = M̂ ν̇_r + ν_r^⊗ M̂ ν_t
        wrench = M_apply(a_hat, nu_r_dot)
        w2 = cross_apply(nu_r, M_apply(a_hat, nu_t))
        for i in range(6):
            wrench[i] += w2[i]
    Ks = _mv(Kd, s_mu)
    if as_printed:
        # J_θᵀ W â − Ĵ_θᵀ K_d s_μ = Ĵ_θᵀ [P_t^{-T}(F(θ)) W â − K_d s_μ]
        f = _mtv(Pinv_F, wrench)
        for i in range(6):
            f[i] -= Ks[i]
    else:
        # eq. (30): τ = Ĵ_θᵀ W â − J_θᵀ K_d s_μ = Ĵ_θᵀ [W â − P_t^{-T}(F(θ)) K_d s_μ]
        f = wrench.copy()
        _gemv_t(f, Pinv_F, Ks, -1.0)
    tau = _mtv(Jb, f)
    return F, Pinv_F, e, e_dot, s_mu, P_rho, nu_t, nu_r, nu_r_dot, wrench, Ks, tau


@_jit
def a_hat_dot_of(Gam, P_d, s_mu, nu_r_dot, nu_r, nu_t):
    """â̇ = −Γ Wᵀ(ν̇_r, ν_r, ν_t) u, u = P_t(ρ_d) s_μ (eq. 25), without forming W."""
    u = _mv(P_d, s_mu)
    Wtu = Yt_apply(nu_r_dot, u)  # Wᵀ u = Y(ν̇_r)ᵀ u + Y(ν_t)ᵀ (ν_r^⊗)ᵀ u
    W2 = Yt_apply(nu_t, crossT_apply(nu_r, u))
    for m in range(10):
        Wtu[m] += W2[m]
    a_hat_dot = np.zeros(10)
    _gemv(a_hat_dot, Gam, Wtu, -1.0)
    return a_hat_dot


@_jit
def mu_tip_output(
    theta_dot,
    rho,
    rho_dot,
    p,
    R,
    Jb,
    rho_d,
    rho_dot_d,
    rho_ddot_d,
    P_d,
    Pdot_d,
    mu,
    Lam,
    Kd,
    Gam,
    a_hat,
    zero_ff,
    adaptive,
    as_printed=False,
):
    """(τ, ż) of eqs. (30) and (25) (ż empty unless ``adaptive``).

    Parameters
    ----------
    theta_dot, rho, rho_dot : ndarray (6,)
        θ̇, ρ, ρ̇ of the measurement.
    p, R : ndarray (3,), (3, 3)
        Placement of the rigid end-effector frame at θ (F(θ) in ρ-coordinates).
    Jb : ndarray (6, 6)
        Ĵ_θ(θ, 0), the rigid LOCAL frame Jacobian.
    rho_d, rho_dot_d, rho_ddot_d : ndarray (6,)
        ρ_d, ρ̇_d, ρ̈_d at t.
    P_d, Pdot_d : ndarray (6, 6)
        P_t(ρ_d) and Ṗ_t(ρ_d, ρ̇_d).
    mu : float
        μ.
    Lam, Kd, Gam : ndarray (6, 6), (6, 6), (10, 10)
        Λ, K_d, Γ.
    a_hat : ndarray (10,)
        â (ignored when ``zero_ff``).
    zero_ff, adaptive : bool
        PD law (no feed-forward); adaptive law (return â̇).
    as_printed : bool
        Eq. (30) as typeset in the paper (diagnostic), see :func:`mu_tip_terms`.

    Returns
    -------
    tau : ndarray (6,)
    z_dot : ndarray (10,) or (0,)
    """
    theta_dot, rho, rho_dot, p, R, Jb, rho_d, rho_dot_d, rho_ddot_d, P_d, Pdot_d, Lam, Kd, Gam, a_hat = unowned(
        (theta_dot, rho, rho_dot, p, R, Jb, rho_d, rho_dot_d, rho_ddot_d, P_d, Pdot_d, Lam, Kd, Gam, a_hat)
    )
    (F, Pinv_F, e, e_dot, s_mu, P_rho, nu_t, nu_r, nu_r_dot, wrench, Ks, tau) = mu_tip_terms(
        theta_dot,
        rho,
        rho_dot,
        p,
        R,
        Jb,
        rho_d,
        rho_dot_d,
        rho_ddot_d,
        P_d,
        Pdot_d,
        mu,
        Lam,
        Kd,
        a_hat,
        zero_ff,
        as_printed,
    )
    if adaptive:
        return tau, a_hat_dot_of(Gam, P_d, s_mu, nu_r_dot, nu_r, nu_t)
    return tau, np.zeros(0)


# ============================================================================ the Jacobian
@_jit
def body_jacobian_derivatives(Jb, Jt, F, Pinv_F):
    """∂Ĵ_θ/∂θ_k and ∂J_θ/∂θ_k, stacked [k, :, :] (6×6×6).

    ∂Ĵ_θ[:, j]/∂θ_k = ad(Ĵ_θ[:, j]) Ĵ_θ[:, k] for k > j (0 otherwise), and
    ∂J_θ/∂θ_k = P_t⁻¹(F) (∂Ĵ_θ/∂θ_k − Ṗ_t(F, J_θ[:, k]) J_θ).
    """
    dJb = np.zeros((N, 6, N))
    for k in range(N):
        v0, v1, v2, w0, w1, w2 = Jb[0, k], Jb[1, k], Jb[2, k], Jb[3, k], Jb[4, k], Jb[5, k]
        for j in range(k):
            # ad_ξ η = col{ω × v' + v × ω', ω × ω'}, ξ = Ĵ_θ[:, j] = col{v, ω}, η = Ĵ_θ[:, k]
            a0, a1, a2, b0, b1, b2 = Jb[0, j], Jb[1, j], Jb[2, j], Jb[3, j], Jb[4, j], Jb[5, j]
            dJb[k, 0, j] = (-b2 * v1 + b1 * v2) + (-a2 * w1 + a1 * w2)
            dJb[k, 1, j] = (b2 * v0 - b0 * v2) + (a2 * w0 - a0 * w2)
            dJb[k, 2, j] = (-b1 * v0 + b0 * v1) + (-a1 * w0 + a0 * w1)
            dJb[k, 3, j] = -b2 * w1 + b1 * w2
            dJb[k, 4, j] = b2 * w0 - b0 * w2
            dJb[k, 5, j] = -b1 * w0 + b0 * w1
    dJt = np.zeros((N, 6, N))
    col = np.empty(6)
    for k in range(N):
        for i in range(6):
            col[i] = Jt[i, k]
        D = dJb[k].copy()
        _gemm(D, P_t_dot(F, col), Jt, -1.0)
        _gemm(dJt[k], Pinv_F, D, 1.0)
    return dJb, dJt


@_jit
def mu_tip_jacobian(
    theta_dot,
    rho,
    rho_dot,
    p,
    R,
    Jb,
    rho_d,
    rho_dot_d,
    rho_ddot_d,
    P_d,
    Pdot_d,
    mu,
    Lam,
    Kd,
    Gam,
    a_hat,
    zero_ff,
    adaptive,
    as_printed=False,
):
    """Analytic (∂τ/∂y, ∂τ/∂z, ∂ż/∂y, ∂ż/∂z), y = col{θ, θ̇, ρ, ρ̇}; arguments as :func:`mu_tip_output`.

    ``as_printed`` (the eq.-30 diagnostic τ = J_θᵀ W â − Ĵ_θᵀ K_d s_μ) swaps the roles of Ĵ_θ and
    J_θ in the τ rows; ż does not depend on it.

    Returns
    -------
    tuple of ndarray
        (6×24, 6×10, 10×24, 10×10) for the adaptive law, else (6×24, 6×0, 0×24, 0×0).
    """
    (F, Pinv_F, e, e_dot, s_mu, P_rho, nu_t, nu_r, nu_r_dot, wrench, Ks, tau) = mu_tip_terms(
        theta_dot, rho, rho_dot, p, R, Jb, rho_d, rho_dot_d, rho_ddot_d, P_d, Pdot_d, mu, Lam, Kd, a_hat, zero_ff
    )
    Jt = _mm(Pinv_F, Jb)  # J_θ(θ, 0)
    dJb, dJt = body_jacobian_derivatives(Jb, Jt, F, Pinv_F)
    # τ = J_ffᵀ W â − J_fbᵀ K_d s_μ: (J_ff, J_fb) = (Ĵ_θ, J_θ) by eq. (30), (J_θ, Ĵ_θ) as printed
    J_ff, J_fb, dJ_ff, dJ_fb = (Jt, Jb, dJt, dJb) if as_printed else (Jb, Jt, dJb, dJt)
    # ---- ρ̃_μ, ρ̃̇_μ, s_μ
    de = np.zeros((6, NY))
    dedot = np.zeros((6, NY))
    for i in range(6):
        for k in range(N):
            de[i, _TH + k] = (1.0 - mu) * Jt[i, k]
            acc = 0.0
            for j in range(N):
                acc += dJt[k, i, j] * theta_dot[j]
            dedot[i, _TH + k] = (1.0 - mu) * acc
            dedot[i, _THD + k] = (1.0 - mu) * Jt[i, k]
        de[i, _R + i] = mu
        dedot[i, _RD + i] = mu
    ds = dedot.copy()
    _gemm(ds, Lam, de, 1.0)
    # ---- ν_t, ν_r, ν̇_r
    dnu_t = np.zeros((6, NY))
    _set_block(dnu_t, 0, _R, dPx_drho(rho, rho_dot))
    _set_block(dnu_t, 0, _RD, P_rho)
    PL = _mm(P_d, Lam)
    dnu_r = np.zeros((6, NY))
    _gemm(dnu_r, PL, de, -1.0)  # −P_t(ρ_d) Λ dρ̃_μ
    dnu_r_dot = np.zeros((6, NY))
    _gemm(dnu_r_dot, _mm(Pdot_d, Lam), de, -1.0)  # −Ṗ_t Λ dρ̃_μ − P_t Λ dρ̃̇_μ
    _gemm(dnu_r_dot, PL, dedot, -1.0)
    # ---- τ = Ĵ_θᵀ w − J_θᵀ K_d s, w = W â = M̂ ν̇_r + ν_r^⊗ M̂ ν_t
    dtau_dy = np.zeros((N, NY))
    _gemm(dtau_dy, _mtm(J_fb, Kd), ds, -1.0)
    if not zero_ff:
        Mh = mass_matrix(a_hat)
        dw = _mm(Mh, dnu_r_dot)
        _gemm(dw, cross_op_right(_mv(Mh, nu_t)), dnu_r, 1.0)
        _gemm(dw, _mm(cross_op(nu_r), Mh), dnu_t, 1.0)
        _gemm_t(dtau_dy, J_ff, dw, 1.0)
    for k in range(N):
        for j in range(N):
            acc = 0.0
            for i in range(6):
                acc += dJ_ff[k, i, j] * wrench[i] - dJ_fb[k, i, j] * Ks[i]
            dtau_dy[j, _TH + k] += acc
    if not adaptive:
        return dtau_dy, np.zeros((N, 0)), np.zeros((0, NY)), np.zeros((0, 0))
    dtau_dz = _mtm(J_ff, regressor(nu_r_dot, nu_r, nu_t))
    # ---- ż = −Γ Wᵀ u, u = P_t(ρ_d) s.  Wᵀu = Y(u)ᵀ ν̇_r + Y(g)ᵀ ν_t, g = (ν_r^⊗)ᵀ u
    u = _mv(P_d, s_mu)
    Xr = cross_op(nu_r)
    g = _mtv(Xr, u)
    du = _mm(P_d, ds)
    # ∂g/∂ν_r: (ν^⊗)ᵀ u = Q(u) ν with Q(u) = [[u2^×, u1^×], [0, u2^×]]
    Q = np.zeros((6, 6))
    _skew_into(Q, 0, 0, u[3:], 1.0)
    _skew_into(Q, 3, 3, u[3:], 1.0)
    _skew_into(Q, 0, 3, u[:3], 1.0)
    dg = _mm(Q, dnu_r)
    _gemm_t(dg, Xr, du, 1.0)
    # Y(ν)ᵀ u = Y(u)ᵀ ν (M_t symmetric): d(Y(ν̇_r)ᵀ u) = Y(u)ᵀ dν̇_r + Y(ν̇_r)ᵀ du
    dWtu = _mtm(mass_times(u), dnu_r_dot)
    _gemm_t(dWtu, mass_times(nu_r_dot), du, 1.0)
    _gemm_t(dWtu, mass_times(g), dnu_t, 1.0)
    _gemm_t(dWtu, mass_times(nu_t), dg, 1.0)
    dzd_dy = np.zeros((10, NY))
    _gemm(dzd_dy, Gam, dWtu, -1.0)
    return dtau_dy, dtau_dz, dzd_dy, np.zeros((10, 10))
