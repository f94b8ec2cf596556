"""Small linear algebra, ρ-kinematics and payload algebra of the μ-tip laws, compiled.

The pieces :mod:`flexpin._kernels.mu_tip` assembles the laws from, each the arithmetic of its
numpy reference (:mod:`flexpin.model.kinematics`, :mod:`flexpin.control.payload_regressor`):
in-place 6×6 products, the 3-2-1 angles of a placement, P_t(ρ) = diag{C_{N+1,0}, S(ψ)} (eq. 3),
its inverse and rate, and the payload's 10-parameter mass matrix, cross operators and regressor
W(ν̇_r, ν_r, ν_t) (eq. 9).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .calls import unowned
from .frames import _zyx


def _jit(fn=None, **kw):
    """``njit(cache=True, error_model="numpy")``: compiled once, cached on disk; a float division
    by zero gives ±inf/nan as in numpy instead of raising (and compiling the exception path)."""
    if fn is None:
        return lambda f: _jit(f, **kw)
    return njit(cache=True, error_model="numpy", **kw)(fn)


# ============================================================================ small linear algebra
# In-place accumulations (C += α A B, …) rather than array expressions: fewer temporaries and
# less code to compile.
@_jit
def _gemm(C, A, B, alpha):
    """C += α A B."""
    C, A, B = unowned((C, A, B))  # (borrowed from the caller; C is written in place, none returned)
    m, k = A.shape
    n = B.shape[1]
    for i in range(m):
        for l in range(k):
            a = alpha * A[i, l]
            for j in range(n):
                C[i, j] += a * B[l, j]


@_jit
def _gemm_t(C, A, B, alpha):
    """C += α Aᵀ B."""
    C, A, B = unowned((C, A, B))
    k, m = A.shape
    n = B.shape[1]
    for l in range(k):
        for i in range(m):
            a = alpha * A[l, i]
            for j in range(n):
                C[i, j] += a * B[l, j]


@_jit
def _gemv(y, A, x, alpha):
    """y += α A x."""
    y, A, x = unowned((y, A, x))
    m, k = A.shape
    for i in range(m):
        acc = 0.0
        for l in range(k):
            acc += A[i, l] * x[l]
        y[i] += alpha * acc


@_jit
def _gemv_t(y, A, x, alpha):
    """y += α Aᵀ x."""
    y, A, x = unowned((y, A, x))
    k, m = A.shape
    for i in range(m):
        acc = 0.0
        for l in range(k):
            acc += A[l, i] * x[l]
        y[i] += alpha * acc


@_jit
def _mm(A, B):
    """A B."""
    C = np.zeros((A.shape[0], B.shape[1]))
    _gemm(C, A, B, 1.0)
    return C


@_jit
def _mtm(A, B):
    """Aᵀ B."""
    C = np.zeros((A.shape[1], B.shape[1]))
    _gemm_t(C, A, B, 1.0)
    return C


@_jit
def _mv(A, x):
    """A x."""
    A, x = unowned((A, x))
    y = np.zeros(A.shape[0])
    _gemv(y, A, x, 1.0)
    return y


@_jit
def _mtv(A, x):
    """Aᵀ x."""
    A, x = unowned((A, x))
    y = np.zeros(A.shape[1])
    _gemv_t(y, A, x, 1.0)
    return y


@_jit(inline="always")  # inlined: no specialisation per literal offset
def _skew_into(X, r, c, w, sign):
    """X[r:r+3, c:c+3] += sign · w^×."""
    X[r, c + 1] -= sign * w[2]
    X[r, c + 2] += sign * w[1]
    X[r + 1, c] += sign * w[2]
    X[r + 1, c + 2] -= sign * w[0]
    X[r + 2, c] -= sign * w[1]
    X[r + 2, c + 1] += sign * w[0]


@_jit(inline="always")
def _set_block(X, r, c, B):
    """X[r:r+m, c:c+n] = B (explicit loops: no slice-assignment machinery to compile)."""
    m, n = B.shape
    for i in range(m):
        for j in range(n):
            X[r + i, c + j] = B[i, j]


# ============================================================================ ρ-kinematics
@_jit
def rho_of_placement(p, R):
    """F = ρ of the placement (p, R): p and the 3-2-1 angles of R (no singularity check)."""
    F = np.empty(6)
    F[0], F[1], F[2] = p[0], p[1], p[2]
    F[3] = math.atan2(R[2, 1], R[2, 2])
    F[4] = math.atan2(-R[2, 0], math.hypot(R[0, 0], R[1, 0]))
    F[5] = math.atan2(R[1, 0], R[0, 0])
    return F


@_jit
def rotation_321(psi0, psi1, psi2):
    """R = Rz(ψ3) Ry(ψ2) Rx(ψ1) (end-effector components → F0); C_{N+1,0} = Rᵀ."""
    r = _zyx(psi0, psi1, psi2)  # (the entries by rows, as a tuple: the chain kernels' R_z R_y R_x)
    R = np.empty((3, 3))
    R[0, 0], R[0, 1], R[0, 2] = r[0], r[1], r[2]
    R[1, 0], R[1, 1], R[1, 2] = r[3], r[4], r[5]
    R[2, 0], R[2, 1], R[2, 2] = r[6], r[7], r[8]
    return R


@_jit
def P_t(rho):
    """P_t(ρ) = diag{C_{N+1,0}, S(ψ)} (eq. 3)."""
    rho = unowned(rho)  # (borrowed from the caller, as in the kernels below)
    r = _zyx(rho[3], rho[4], rho[5])  # R by rows; C = Rᵀ
    c1, s1 = math.cos(rho[3]), math.sin(rho[3])
    c2, s2 = math.cos(rho[4]), math.sin(rho[4])
    P = np.zeros((6, 6))
    P[0, 0], P[0, 1], P[0, 2] = r[0], r[3], r[6]
    P[1, 0], P[1, 1], P[1, 2] = r[1], r[4], r[7]
    P[2, 0], P[2, 1], P[2, 2] = r[2], r[5], r[8]
    P[3, 3], P[3, 5] = 1.0, -s2
    P[4, 4], P[4, 5] = c1, s1 * c2
    P[5, 4], P[5, 5] = -s1, c1 * c2
    return P


@_jit
def P_t_inv(rho):
    """P_t(ρ)⁻¹ = diag{R, S⁻¹(ψ)} in closed form."""
    rho = unowned(rho)
    r = _zyx(rho[3], rho[4], rho[5])
    c1, s1 = math.cos(rho[3]), math.sin(rho[3])
    c2, s2 = math.cos(rho[4]), math.sin(rho[4])
    t2 = s2 / c2
    Pi = np.zeros((6, 6))
    Pi[0, 0], Pi[0, 1], Pi[0, 2] = r[0], r[1], r[2]
    Pi[1, 0], Pi[1, 1], Pi[1, 2] = r[3], r[4], r[5]
    Pi[2, 0], Pi[2, 1], Pi[2, 2] = r[6], r[7], r[8]
    Pi[3, 3], Pi[3, 4], Pi[3, 5] = 1.0, s1 * t2, c1 * t2
    Pi[4, 4], Pi[4, 5] = c1, -s1
    Pi[5, 4], Pi[5, 5] = s1 / c2, c1 / c2
    return Pi


@_jit(inline="always")
def _minus_cross_col(Pd, j, w0, w1, w2, C0j, C1j, C2j):
    """Pd[:3, j] = −ω × C[:, j]."""
    Pd[0, j] = -(-w2 * C1j + w1 * C2j)
    Pd[1, j] = -(w2 * C0j - w0 * C2j)
    Pd[2, j] = -(-w1 * C0j + w0 * C1j)


@_jit
def P_t_dot(rho, rho_dot):
    """Ṗ_t(ρ, ρ̇) = diag{−ω_t^× C, Ṡ(ψ, ψ̇)}, ω_t = S(ψ) ψ̇ (linear in ρ̇)."""
    rho, rho_dot = unowned((rho, rho_dot))
    r = _zyx(rho[3], rho[4], rho[5])
    c1, s1 = math.cos(rho[3]), math.sin(rho[3])
    c2, s2 = math.cos(rho[4]), math.sin(rho[4])
    d0, d1, d2 = rho_dot[3], rho_dot[4], rho_dot[5]
    # ω_t = S(ψ) ψ̇
    w0 = d0 - s2 * d2
    w1 = c1 * d1 + s1 * c2 * d2
    w2 = -s1 * d1 + c1 * c2 * d2
    Pd = np.zeros((6, 6))
    for j in range(3):  # column j of C = Rᵀ: row j of R
        _minus_cross_col(Pd, j, w0, w1, w2, r[3 * j], r[3 * j + 1], r[3 * j + 2])
    Pd[3, 5] = -c2 * d1
    Pd[4, 4], Pd[4, 5] = -s1 * d0, c1 * c2 * d0 - s1 * s2 * d1
    Pd[5, 4], Pd[5, 5] = -c1 * d0, -s1 * c2 * d0 - c1 * s2 * d1
    return Pd


@_jit
def dPx_drho(rho, x):
    """∂(P_t(ρ) x)/∂ρ (6×6; only the ψ columns are non-zero)."""
    R = rotation_321(rho[3], rho[4], rho[5])
    c1, s1 = math.cos(rho[3]), math.sin(rho[3])
    c2, s2 = math.cos(rho[4]), math.sin(rho[4])
    # d(C x_v) = (C x_v)^× S dψ
    y0 = R[0, 0] * x[0] + R[1, 0] * x[1] + R[2, 0] * x[2]
    y1 = R[0, 1] * x[0] + R[1, 1] * x[1] + R[2, 1] * x[2]
    y2 = R[0, 2] * x[0] + R[1, 2] * x[1] + R[2, 2] * x[2]
    Sm = np.zeros((3, 3))
    Sm[0, 0], Sm[0, 2] = 1.0, -s2
    Sm[1, 1], Sm[1, 2] = c1, s1 * c2
    Sm[2, 1], Sm[2, 2] = -s1, c1 * c2
    D = np.zeros((6, 6))
    for j in range(3):
        D[0, 3 + j] = -y2 * Sm[1, j] + y1 * Sm[2, j]
        D[1, 3 + j] = y2 * Sm[0, j] - y0 * Sm[2, j]
        D[2, 3 + j] = -y1 * Sm[0, j] + y0 * Sm[1, j]
    x1, x2 = x[4], x[5]
    D[4, 3], D[5, 3] = -s1 * x1 + c1 * c2 * x2, -c1 * x1 - s1 * c2 * x2
    D[3, 4], D[4, 4], D[5, 4] = -c2 * x2, -s1 * s2 * x2, -c1 * s2 * x2
    return D


@_jit
def _wrap_angle(x):
    """x wrapped into (−π, π] exactly as ``-np.remainder(-x + π, 2π) + π``."""
    a, b = -x + np.pi, 2.0 * np.pi
    r = np.fmod(a, b)
    if r != 0.0:
        if r < 0.0:  # numpy's remainder takes the sign of the divisor b > 0
            r += b
    else:
        r = 0.0
    return -r + np.pi


# ============================================================================ payload algebra
@_jit
def M_apply(a, nu):
    """M_t(a) ν = col{m v − c × ω, c × v + J ω} (eq. 5)."""
    m, c0, c1, c2, J11, J22, J33, J12, J13, J23 = a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7], a[8], a[9]
    v0, v1, v2, w0, w1, w2 = nu[0], nu[1], nu[2], nu[3], nu[4], nu[5]
    r = np.empty(6)
    r[0] = m * v0 - (c1 * w2 - c2 * w1)
    r[1] = m * v1 - (c2 * w0 - c0 * w2)
    r[2] = m * v2 - (c0 * w1 - c1 * w0)
    r[3] = c1 * v2 - c2 * v1 + J11 * w0 + J12 * w1 + J13 * w2
    r[4] = c2 * v0 - c0 * v2 + J12 * w0 + J22 * w1 + J23 * w2
    r[5] = c0 * v1 - c1 * v0 + J13 * w0 + J23 * w1 + J33 * w2
    return r


@_jit
def cross_apply(nu, x):
    """ν^⊗ x = col{ω × f, v × f + ω × n} for x = col{f, n} (eq. 4)."""
    v0, v1, v2, w0, w1, w2 = nu[0], nu[1], nu[2], nu[3], nu[4], nu[5]
    f0, f1, f2, n0, n1, n2 = x[0], x[1], x[2], x[3], x[4], x[5]
    r = np.empty(6)
    r[0], r[1], r[2] = w1 * f2 - w2 * f1, w2 * f0 - w0 * f2, w0 * f1 - w1 * f0
    r[3] = v1 * f2 - v2 * f1 + w1 * n2 - w2 * n1
    r[4] = v2 * f0 - v0 * f2 + w2 * n0 - w0 * n2
    r[5] = v0 * f1 - v1 * f0 + w0 * n1 - w1 * n0
    return r


@_jit
def crossT_apply(nu, u):
    """(ν^⊗)ᵀ u = col{u₂ × v + u₁ × ω, u₂ × ω}."""
    v0, v1, v2, w0, w1, w2 = nu[0], nu[1], nu[2], nu[3], nu[4], nu[5]
    a0, a1, a2, b0, b1, b2 = u[0], u[1], u[2], u[3], u[4], u[5]
    r = np.empty(6)
    r[0] = b1 * v2 - b2 * v1 + a1 * w2 - a2 * w1
    r[1] = b2 * v0 - b0 * v2 + a2 * w0 - a0 * w2
    r[2] = b0 * v1 - b1 * v0 + a0 * w1 - a1 * w0
    r[3], r[4], r[5] = b1 * w2 - b2 * w1, b2 * w0 - b0 * w2, b0 * w1 - b1 * w0
    return r


@_jit
def Yt_apply(nu, u):
    """Y(ν)ᵀ u (10,), Y the mass-times regressor: M_t(a) ν = Y(ν) a."""
    v0, v1, v2, w0, w1, w2 = nu[0], nu[1], nu[2], nu[3], nu[4], nu[5]
    a0, a1, a2, b0, b1, b2 = u[0], u[1], u[2], u[3], u[4], u[5]
    r = np.empty(10)
    r[0] = v0 * a0 + v1 * a1 + v2 * a2
    r[1] = a1 * w2 - a2 * w1 + v1 * b2 - v2 * b1
    r[2] = a2 * w0 - a0 * w2 + v2 * b0 - v0 * b2
    r[3] = a0 * w1 - a1 * w0 + v0 * b1 - v1 * b0
    r[4], r[5], r[6] = w0 * b0, w1 * b1, w2 * b2
    r[7], r[8], r[9] = w1 * b0 + w0 * b1, w2 * b0 + w0 * b2, w2 * b1 + w1 * b2
    return r


@_jit
def mass_times(nu):
    """Y(ν) (6×10) with M_t(a) ν = Y(ν) a."""
    Y = np.zeros((6, 10))
    for i in range(3):
        Y[i, 0] = nu[i]
    _skew_into(Y, 0, 1, nu[3:], 1.0)  # −c × ω = ω × c
    _skew_into(Y, 3, 1, nu[:3], -1.0)  # c × v = −v × c
    w0, w1, w2 = nu[3], nu[4], nu[5]
    Y[3, 4], Y[3, 7], Y[3, 8] = w0, w1, w2
    Y[4, 5], Y[4, 7], Y[4, 9] = w1, w0, w2
    Y[5, 6], Y[5, 8], Y[5, 9] = w2, w0, w1
    return Y


@_jit
def cross_op(nu):
    """ν^⊗ = [[ω^×, 0], [v^×, ω^×]] (eq. 4)."""
    X = np.zeros((6, 6))
    _skew_into(X, 0, 0, nu[3:], 1.0)
    _skew_into(X, 3, 0, nu[:3], 1.0)
    _skew_into(X, 3, 3, nu[3:], 1.0)
    return X


@_jit
def cross_op_right(x):
    """X̄(x) = [[0, −f^×], [−f^×, −n^×]]: ν^⊗ x = X̄(x) ν."""
    X = np.zeros((6, 6))
    _skew_into(X, 0, 3, x[:3], -1.0)
    _skew_into(X, 3, 0, x[:3], -1.0)
    _skew_into(X, 3, 3, x[3:], -1.0)
    return X


@_jit
def mass_matrix(a):
    """M_t(a) = [[m 1, −c^×], [c^×, J]] (eq. 5)."""
    M = np.zeros((6, 6))
    for i in range(3):
        M[i, i] = a[0]
    _skew_into(M, 0, 3, a[1:4], -1.0)
    _skew_into(M, 3, 0, a[1:4], 1.0)
    M[3, 3], M[4, 4], M[5, 5] = a[4], a[5], a[6]
    M[3, 4] = M[4, 3] = a[7]
    M[3, 5] = M[5, 3] = a[8]
    M[4, 5] = M[5, 4] = a[9]
    return M


@_jit
def regressor(nu_r_dot, nu_r, nu_t):
    """W(ν̇_r, ν_r, ν_t) = Y(ν̇_r) + ν_r^⊗ Y(ν_t) (6×10, eq. 9)."""
    W = mass_times(nu_r_dot)
    _gemm(W, cross_op(nu_r), mass_times(nu_t), 1.0)
    return W
