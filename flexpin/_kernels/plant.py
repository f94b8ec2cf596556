"""Compiled (numba) kernels of the truth model's hot path.

The integrator evaluates the closed loop ~10⁴ times per run; each evaluation is two Pinocchio
C++ passes (CRBA, NLE) followed by a few dozen small-array operations (the modal projection
M = Tᵀ M_fine T, the 3-2-1 angles of the tip, ρ̇ from the tip twist) whose cost in numpy is
dominated by per-call overhead.  These kernels do that arithmetic in one compiled call.  They
compute exactly what the numpy code in :mod:`flexpin.model.kinematics` and :mod:`flexpin.model.arm`
computes (tests compare the two); they do no input checking beyond the Euler singularity.

Compiled on first use and cached on disk (``cache=True``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .calls import call_kernel, unowned
from .chain import inverse_dynamics, mass_matrix, tip_motion
from .rigid import rigid_ee_motion
from .rigid import rigid_placement_and_jacobian  # noqa: F401  (control calls it through this module)
from .layouts import EULER_SINGULAR_COS
from .mu_tip import desired_P
from .tip_algebra import rho_of_placement, rotation_321


# ---- small dense products in loops, not numpy's ``@``: numba's ``@`` calls BLAS through
# scipy.linalg.cython_blas, whose import (0.19 s) every process that runs the kernels would then
# pay at every start; at these sizes (≤ 6 × 200) the loops cost no more.
@njit(cache=True)
def mat_mul(A, B):
    """A B (2-D arrays, any layout)."""
    m, kk = A.shape
    nn = B.shape[1]
    C = np.zeros((m, nn))
    for i in range(m):
        for p in range(kk):
            a = A[i, p]
            for j in range(nn):
                C[i, j] += a * B[p, j]
    return C


@njit(cache=True, inline="always")
def mat_vec(A, x):
    """A x."""
    m, kk = A.shape
    y = np.zeros(m)
    for i in range(m):
        acc = 0.0
        for p in range(kk):
            acc += A[i, p] * x[p]
        y[i] = acc
    return y


@njit(cache=True, inline="always")
def mat_t_vec(A, x):
    """Aᵀ x."""
    m, kk = A.shape
    y = np.zeros(kk)
    for p in range(m):
        xp = x[p]
        for i in range(kk):
            y[i] += A[p, i] * xp
    return y


@njit(cache=True)
def rho_of(R, p):
    """ρ = [p, ψ] of a placement (R, p); NaN angles at the Euler singularity |ψ2| = π/2."""
    R, p = unowned((R, p))  # (borrowed from the caller; the small kernels here do the same)
    rho = rho_of_placement(p, R)
    if math.hypot(R[0, 0], R[1, 0]) < EULER_SINGULAR_COS:
        for i in range(3, 6):
            rho[i] = np.nan
    return rho


@njit(cache=True, inline="always")
def _s_inv3(psi0, psi1, w0, w1, w2):
    """S(ψ)⁻¹ w (closed form) as a tuple, from ψ1, ψ2 and w."""
    c1, s1 = math.cos(psi0), math.sin(psi0)
    c2, s2 = math.cos(psi1), math.sin(psi1)
    return w0 + (s1 * w1 + c1 * w2) * s2 / c2, c1 * w1 - s1 * w2, (s1 * w1 + c1 * w2) / c2


@njit(cache=True)
def S_inv_apply(psi, w):
    """S(ψ)⁻¹ w (closed form)."""
    out = np.empty(3)
    out[0], out[1], out[2] = _s_inv3(psi[0], psi[1], w[0], w[1], w[2])
    return out


@njit(cache=True)
def rho_dot_of(rho, R, nu):
    """ρ̇ = P_t(ρ)⁻¹ ν_t = [R v_t, S(ψ)⁻¹ ω_t] for the body twist ν_t = [v_t, ω_t]."""
    rho, R, nu = unowned((rho, R, nu))
    out = np.empty(6)
    for i in range(3):
        out[i] = R[i, 0] * nu[0] + R[i, 1] * nu[1] + R[i, 2] * nu[2]
    out[3], out[4], out[5] = _s_inv3(rho[3], rho[4], nu[3], nu[4], nu[5])  # S(ψ)⁻¹ ω_t
    return out


@njit(cache=True)
def rho_rates_of(R, p, nu, nu_dot):
    """(ρ, ρ̇, ρ̈) of a frame from its placement, LOCAL twist ν and LOCAL acceleration ν̇.

    ρ̈ = P_t⁻¹ (ν̇ − Ṗ_t ρ̇), Ṗ_t = diag{−(S ψ̇)^× Rᵀ, Ṡ(ψ, ψ̇)}.
    """
    R, p, nu, nu_dot = unowned((R, p, nu, nu_dot))
    rho = rho_of(R, p)
    rho_dot = rho_dot_of(rho, R, nu)
    pd = (rho_dot[3], rho_dot[4], rho_dot[5])
    c1, s1 = math.cos(rho[3]), math.sin(rho[3])
    c2, s2 = math.cos(rho[4]), math.sin(rho[4])
    # ω = S ψ̇, and Ṗ_t ρ̇ = [−ω × (Rᵀ ṗ), Ṡ ψ̇]
    w0 = pd[0] - s2 * pd[2]
    w1 = c1 * pd[1] + s1 * c2 * pd[2]
    w2 = -s1 * pd[1] + c1 * c2 * pd[2]
    u = np.empty(3)
    for i in range(3):
        u[i] = R[0, i] * rho_dot[0] + R[1, i] * rho_dot[1] + R[2, i] * rho_dot[2]
    a = np.empty(6)
    a[0] = nu_dot[0] + (w1 * u[2] - w2 * u[1])
    a[1] = nu_dot[1] + (w2 * u[0] - w0 * u[2])
    a[2] = nu_dot[2] + (w0 * u[1] - w1 * u[0])
    d1, d2 = pd[0], pd[1]
    a[3] = nu_dot[3] - (-c2 * d2 * pd[2])
    a[4] = nu_dot[4] - (-s1 * d1 * pd[1] + (c1 * c2 * d1 - s1 * s2 * d2) * pd[2])
    a[5] = nu_dot[5] - (-c1 * d1 * pd[1] + (-s1 * c2 * d1 - c1 * s2 * d2) * pd[2])
    rho_ddot = rho_dot_of(rho, R, a)
    return rho, rho_dot, rho_ddot


@njit(cache=True)
def modal_terms(Mf, hf, T, Tt, K, D, q, v):
    """M = Tᵀ M_fine T and n = Tᵀ h_fine + D q̇ + K q (so that M q̈ = B τ − n)."""
    M = mat_mul(Tt, mat_mul(Mf, T))
    n = mat_vec(Tt, hf) + mat_vec(K, q) + mat_vec(D, v)
    return M, n


@njit(cache=True, inline="always")
def add_geometric_force(cd, q, out):
    """out += ∂V_geo/∂q, the geometric-stiffening force of the chain's links
    (:func:`flexpin.model.stiffening.force`): per link and axial mode m, g_m = ½ (q_vᵀ G_m q_v +
    q_wᵀ G_m q_w), N̄_m = a_m + g_m/k_m; f_a_m = g_m, f_v = Σ N̄_m G_m q_v, f_w = Σ N̄_m G_m q_w."""
    for l in range(cd.gon.size):
        if cd.gon[l] == 0:
            continue
        off, nb = cd.off[l], cd.gnb[l]
        ia = off + 2 * nb
        for m in range(cd.gna[l]):
            Gv = np.zeros(nb)
            Gw = np.zeros(nb)
            for i in range(nb):
                for j in range(nb):
                    Gv[i] += cd.gG[l, m, i, j] * q[off + j]
                    Gw[i] += cd.gG[l, m, i, j] * q[off + nb + j]
            g = 0.0
            for i in range(nb):
                g += 0.5 * (q[off + i] * Gv[i] + q[off + nb + i] * Gw[i])
            Nb = q[ia + m] + g / cd.gk[l, m]
            out[ia + m] += g
            for i in range(nb):
                out[off + i] += Nb * Gv[i]
                out[off + nb + i] += Nb * Gw[i]


@njit(cache=True)
def tangent_stiffness(cd, K, q):
    """K + ∂²V_geo/∂q² at q (:func:`flexpin.model.stiffening.tangent`); K itself when no link has
    geometric stiffening.  The Jacobians use it in place of K."""
    if cd.ngeo == 0:
        return K
    Kt = K.copy()
    for l in range(cd.gon.size):
        if cd.gon[l] == 0:
            continue
        off, nb = cd.off[l], cd.gnb[l]
        ia = off + 2 * nb
        for m in range(cd.gna[l]):
            Gv = np.zeros(nb)
            Gw = np.zeros(nb)
            for i in range(nb):
                for j in range(nb):
                    Gv[i] += cd.gG[l, m, i, j] * q[off + j]
                    Gw[i] += cd.gG[l, m, i, j] * q[off + nb + j]
            g = 0.0
            for i in range(nb):
                g += 0.5 * (q[off + i] * Gv[i] + q[off + nb + i] * Gw[i])
            k = cd.gk[l, m]
            Nb = q[ia + m] + g / k
            for i in range(nb):
                Kt[ia + m, off + i] += Gv[i]
                Kt[off + i, ia + m] += Gv[i]
                Kt[ia + m, off + nb + i] += Gw[i]
                Kt[off + nb + i, ia + m] += Gw[i]
                for j in range(nb):
                    Kt[off + i, off + j] += Nb * cd.gG[l, m, i, j] + Gv[i] * Gv[j] / k
                    Kt[off + nb + i, off + nb + j] += Nb * cd.gG[l, m, i, j] + Gw[i] * Gw[j] / k
                    Kt[off + i, off + nb + j] += Gv[i] * Gw[j] / k
                    Kt[off + nb + j, off + i] += Gv[i] * Gw[j] / k
    return Kt


@njit(cache=True, inline="always")
def chain_state_terms(cd, K, D, q, v):
    """(M, n, ρ, ρ̇) of :meth:`flexpin.model.arm.FlexibleArm._state_terms` from the compiled chain
    dynamics (:mod:`flexpin._kernels.chain`) instead of the fine Pinocchio model; n includes the
    geometric-stiffening force of the links that have it (:func:`add_geometric_force`)."""
    h, R, p, nu, _ = call_kernel(inverse_dynamics, cd, q, v, np.zeros(q.size))
    M = call_kernel(mass_matrix, cd, q)
    # n = h + K q + D q̇, written into h (the arithmetic of the array expression, no temporaries)
    n = h
    for i in range(n.size):
        kq = 0.0
        dv = 0.0
        for p_ in range(q.size):
            kq += K[i, p_] * q[p_]
        for p_ in range(v.size):
            dv += D[i, p_] * v[p_]
        n[i] = (n[i] + kq) + dv
    if cd.ngeo:
        add_geometric_force(cd, q, n)
    rho = rho_of(R, p)
    return M, n, rho, rho_dot_of(rho, R, nu)


@njit(cache=True)
def chain_tip_state(cd, q, v):
    """(ρ, ρ̇, R, p) of the end effector from the compiled chain kinematics (ρ NaN-marked at the
    Euler singularity)."""
    R, p, nu = tip_motion(cd, q, v)
    rho = rho_of(R, p)
    return rho, rho_dot_of(rho, R, nu), R, p


@njit(cache=True)
def cycloid_joint(theta_start, theta_final, T, t):
    """θ_d, θ̇_d, θ̈_d of :meth:`flexpin.control.trajectory.CycloidalTrajectory.joint` (same formulas)."""
    theta_start, theta_final = unowned((theta_start, theta_final))
    n = theta_start.size
    if t >= T:
        return theta_final.copy(), np.zeros(n), np.zeros(n)
    if t <= 0.0:
        return theta_start.copy(), np.zeros(n), np.zeros(n)
    w = 2.0 * np.pi / T
    # element by element, the same operations as the array expressions
    # θ_s + d (t/T − sin(wt)/2π), d (1 − cos(wt))/T, d w sin(wt)/T with d = θ_f − θ_s (no temporaries)
    a0 = t / T - np.sin(w * t) / (2.0 * np.pi)
    a1 = (1.0 - np.cos(w * t)) / T
    a2 = w * np.sin(w * t) / T
    th, thd, thdd = np.empty(n), np.empty(n), np.empty(n)
    for i in range(n):
        d = theta_final[i] - theta_start[i]
        th[i] = theta_start[i] + d * a0
        thd[i] = d * a1
        thdd[i] = d * a2
    return th, thd, thdd


@njit(cache=True)
def cycloid_desired(cd, theta_start, theta_final, T, t):
    """(ρ_d, ρ̇_d, ρ̈_d, P_t(ρ_d), Ṗ_t(ρ_d, ρ̇_d)) of :class:`flexpin.control.trajectory.CycloidalTrajectory`
    at time t through the rigid chain ``cd`` (ρ_d NaN-marked at the Euler singularity)."""
    cd, theta_start, theta_final = unowned((cd, theta_start, theta_final))
    th, thd, thdd = cycloid_joint(theta_start, theta_final, T, t)
    R, p, nu, nu_dot = rigid_ee_motion(cd, th, thd, thdd)
    rho, rho_dot, rho_ddot = rho_rates_of(R, p, nu, nu_dot)
    P_d, Pdot_d = desired_P(rho, rho_dot)
    return rho, rho_dot, rho_ddot, P_d, Pdot_d


@njit(cache=True, inline="always")
def cholesky(M):
    """Lower Cholesky factor L of a symmetric positive-definite M (M = L Lᵀ); NaN if M is not
    positive definite.  Written out: for the 18 × 18 mass matrix it costs a fifth of LAPACK's
    general solve as called from numba."""
    n = M.shape[0]
    L = np.zeros((n, n))
    for j in range(n):
        s = M[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:
            L[:, :] = np.nan
            return L
        d = math.sqrt(s)
        L[j, j] = d
        inv = 1.0 / d
        for i in range(j + 1, n):
            s = M[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s * inv
    return L


@njit(cache=True, inline="always")
def cholesky_solve(L, B):
    """X with L Lᵀ X = B (B: (n,) or (n, m); a new array).  Row operations over all right-hand
    sides at once (contiguous in memory)."""
    X = B.copy()
    n = L.shape[0]
    X2 = X.reshape((n, -1))
    m = X2.shape[1]
    for i in range(n):
        for k in range(i):
            lik = L[i, k]
            if lik != 0.0:
                for c in range(m):
                    X2[i, c] -= lik * X2[k, c]
        inv = 1.0 / L[i, i]
        for c in range(m):
            X2[i, c] *= inv
    for i in range(n - 1, -1, -1):
        for k in range(i + 1, n):
            lki = L[k, i]
            if lki != 0.0:
                for c in range(m):
                    X2[i, c] -= lki * X2[k, c]
        inv = 1.0 / L[i, i]
        for c in range(m):
            X2[i, c] *= inv
    return X


@njit(cache=True, inline="always")
def accel(M, n, tau):
    """q̈ = M⁻¹ (B τ − n), B = [E; 0] (Cholesky: M is symmetric positive definite)."""
    rhs = -n
    rhs[: tau.size] += tau
    return cholesky_solve(cholesky(M), rhs)


@njit(cache=True, inline="always")
def times_T(A, T_csr, n):
    """A T for the sparse map q_fine = T q given by rows (``T_csr`` = (ptr, col, val), n columns;
    see :func:`project`): the products of :func:`mat_mul` (A, T dense) that are not × 0, summed
    in the same order (row r of T ascending), so the same numbers for finite A."""
    ptr, col, val = T_csr
    m = A.shape[0]
    C = np.zeros((m, n))
    for i in range(m):
        for r in range(ptr.size - 1):
            a = A[i, r]
            for k in range(ptr[r], ptr[r + 1]):
                C[i, col[k]] += a * val[k]
    return C


@njit(cache=True)
def tip_rate_jacobians(rho, R, nu, Jb, dnu_dq, T_csr, n):
    """(J, ∂ρ̇/∂q) of the tip from Pinocchio's LOCAL frame Jacobian and velocity derivatives.

    J = P_t⁻¹ Ĵ T and ∂ρ̇/∂q = P_t⁻¹ (∂ν/∂q) T + ∂(P_t⁻¹(ρ) ν)/∂ψ · J[3:], the ψ-derivative by
    central differences (step 1e-6) of the closed forms R(ψ), S(ψ)⁻¹ — the arithmetic of
    :meth:`flexpin.model.arm.FlexibleArm._tip_derivatives_after_rnea_numpy`.  T (fine × n) by its rows
    ``T_csr`` (:func:`times_T`: 6 × 186 products for the SRMS instead of 6 × 114 × 18).
    """
    Pinv = np.zeros((6, 6))
    Pinv[:3, :3] = R
    c1, s1 = math.cos(rho[3]), math.sin(rho[3])
    c2, s2 = math.cos(rho[4]), math.sin(rho[4])
    t2 = s2 / c2
    Pinv[3, 3], Pinv[3, 4], Pinv[3, 5] = 1.0, s1 * t2, c1 * t2
    Pinv[4, 4], Pinv[4, 5] = c1, -s1
    Pinv[5, 4], Pinv[5, 5] = s1 / c2, c1 / c2
    J = mat_mul(Pinv, times_T(Jb, T_csr, n))
    D = np.zeros((6, 3))
    h = 1e-6
    for i in range(3):
        pp = rho[3:].copy()
        pm = rho[3:].copy()
        pp[i] += h
        pm[i] -= h
        Rp, Rm = rotation_321(pp[0], pp[1], pp[2]), rotation_321(pm[0], pm[1], pm[2])
        wp, wm = S_inv_apply(pp, nu[3:]), S_inv_apply(pm, nu[3:])
        for r in range(3):
            D[r, i] = (
                (Rp[r, 0] - Rm[r, 0]) * nu[0] + (Rp[r, 1] - Rm[r, 1]) * nu[1] + (Rp[r, 2] - Rm[r, 2]) * nu[2]
            ) / (2 * h)
            D[3 + r, i] = (wp[r] - wm[r]) / (2 * h)
    drho_dot_dq = mat_mul(Pinv, times_T(dnu_dq, T_csr, n)) + mat_mul(D, J[3:])
    return J, drho_dot_dq


@njit(cache=True)
def _chain(D, Jtip, drho_dot_dq, nj, with_q):
    """∂(·)/∂q (with_q) or ∂(·)/∂q̇ of a function of y = col{θ, θ̇, ρ, ρ̇} with ∂·/∂y = D:
    ∂y/∂q = [E; 0; J; ∂ρ̇/∂q], ∂y/∂q̇ = [0; E; 0; J]."""
    rd = np.ascontiguousarray(D[:, 2 * nj + 6 : 2 * nj + 12])
    if with_q:
        out = mat_mul(D[:, 2 * nj : 2 * nj + 6], Jtip) + mat_mul(rd, drho_dot_dq)
        out[:, :nj] += D[:, :nj]
    else:
        out = mat_mul(rd, Jtip)
        out[:, :nj] += D[:, nj : 2 * nj]
    return out


@njit(cache=True)
def project(A, ptr, col, val, n):
    """Tᵀ A T for the sparse map q_fine = T q given by rows (CSR: row r has the entries
    val[ptr[r]:ptr[r+1]] in columns col[ptr[r]:ptr[r+1]]): each fine coordinate of the SRMS
    depends on at most two modes, so this is ~10x less arithmetic than the dense product."""
    nf = A.shape[0]
    C = np.zeros((n, nf))  # Tᵀ A, row by row of A (contiguous)
    for r in range(nf):
        for k in range(ptr[r], ptr[r + 1]):
            c, w = col[k], val[k]
            for j in range(nf):
                C[c, j] += w * A[r, j]
    out = np.zeros((n, n))
    for r in range(nf):
        for k in range(ptr[r], ptr[r + 1]):
            c, w = col[k], val[k]
            for i in range(n):
                out[i, c] += C[i, r] * w
    return out


@njit(cache=True)
def closed_loop_jacobian(M, Rq, Rv, K, D, dtq, dtv, dtz, dtau_dt, dzq, dzv, dzz, dzdt):
    """(∂f/∂x, ∂f/∂t) of f = col{q̇, M⁻¹(B τ − n), ż} from the plant and controller pieces.

    Rq, Rv : Tᵀ ∂(RNEA)/∂q_fine T, Tᵀ ∂(RNEA)/∂v_fine T at (q, q̇, q̈) (Pinocchio, :func:`project`);
    dtq, dtv, dtz : ∂τ/∂q, ∂τ/∂q̇, ∂τ/∂z; dzq, dzv, dzz : the same of ż; dtau_dt, dzdt : ∂/∂t.
    ∂q̈/∂(q, q̇, z) = M⁻¹ [B ∂τ − Tᵀ ∂RNEA T − (K, D, 0)] (the ∂M/∂q q̈ part is inside ∂RNEA).
    """
    n = M.shape[0]
    nj = dtq.shape[0]
    nz = dtz.shape[1]
    N = 2 * n + nz
    rhs = np.zeros((n, N + 1))
    for i in range(n):
        for j in range(n):
            rhs[i, j] = -(Rq[i, j] + K[i, j])
            rhs[i, n + j] = -(Rv[i, j] + D[i, j])
    for i in range(nj):
        for j in range(n):
            rhs[i, j] += dtq[i, j]
            rhs[i, n + j] += dtv[i, j]
        for j in range(nz):
            rhs[i, 2 * n + j] = dtz[i, j]
        rhs[i, N] = dtau_dt[i]
    sol = cholesky_solve(cholesky(M), rhs)
    J = np.zeros((N, N))
    for i in range(n):
        J[i, n + i] = 1.0
    J[n : 2 * n, :] = sol[:, :N]
    dfdt = np.zeros(N)
    dfdt[n : 2 * n] = sol[:, N]
    if nz:
        J[2 * n :, :n] = dzq
        J[2 * n :, n : 2 * n] = dzv
        J[2 * n :, 2 * n :] = dzz
        dfdt[2 * n :] = dzdt
    return J, dfdt
