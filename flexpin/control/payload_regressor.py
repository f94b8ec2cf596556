"""The payload regressor W of eq. (9) and the body-frame algebra of the μ-tip laws.

    W(ν̇_r, ν_r, ν_t) a = M_t ν̇_r + ν_r^⊗ M_t ν_t          (eqs. 4, 5, 9)

with a = col{m_t, c_t, j_t} ordered as :attr:`flexpin.Payload.params`.  Besides :func:`regressor`
this module holds the allocation-free products the laws evaluate ~10⁵ times per run (M_t(a) ν,
Y(ν)ᵀ u, (ν^⊗)ᵀ u, ν^⊗ x) and the small kinematic derivatives of their analytic Jacobian.
"""

from __future__ import annotations

import math

import numpy as np

from .._checks import vector
from ..model.kinematics import P_t_dot_fast, P_t_fast, P_t_inv_fast, S, S_dot, S_inv, rotation_321, skew
from ..model.kinematics import floats_of as _floats
from ..model.payload import cross_op

__all__ = ["regressor", "mass_times", "cross_op_right"]


# ============================================================================ small kinematics
# The unchecked kernels of flexpin.kinematics (the controller is evaluated ~10⁵ times per run;
# kinematics.P_t validates its input first).

_sk = skew
_S_inv = S_inv
_S_dot = S_dot
_P = P_t_fast
_P_inv = P_t_inv_fast
_P_dot = P_t_dot_fast


def _block_diag(A, B) -> np.ndarray:
    """diag{A, B} (6×6) of two 3×3 blocks, as P_t = diag{C, S}."""
    P = np.zeros((6, 6))
    P[:3, :3] = A
    P[3:, 3:] = B
    return P


def _C_S(psi) -> tuple[np.ndarray, np.ndarray]:
    """C_{N+1,0} = Rᵀ and S(ψ) for R = Rz(ψ3)Ry(ψ2)Rx(ψ1)."""
    return rotation_321(psi).T, S(psi)


def _P_apply(rho, x) -> np.ndarray:
    """P_t(ρ) x = col{C(ψ) x_v, S(ψ) x_ψ} (eq. 3) without forming P_t: the body twist ν_t of ρ̇ = x
    (hot path: every evaluation of a law in numpy)."""
    _, _, _, p1, p2, p3 = _floats(rho)
    a0, a1, a2, d1, d2, d3 = _floats(x)
    c1, s1 = math.cos(p1), math.sin(p1)
    c2, s2 = math.cos(p2), math.sin(p2)
    c3, s3 = math.cos(p3), math.sin(p3)
    # C = Rᵀ, R = Rz(ψ3) Ry(ψ2) Rx(ψ1) (kinematics.rotation_321)
    return np.array(
        (
            c3 * c2 * a0 + s3 * c2 * a1 - s2 * a2,
            (c3 * s2 * s1 - s3 * c1) * a0 + (s3 * s2 * s1 + c3 * c1) * a1 + c2 * s1 * a2,
            (c3 * s2 * c1 + s3 * s1) * a0 + (s3 * s2 * c1 - c3 * s1) * a1 + c2 * c1 * a2,
            d1 - s2 * d3,
            c1 * d2 + s1 * c2 * d3,
            -s1 * d2 + c1 * c2 * d3,
        )
    )


def _dPx_drho(rho, x, C=None, S=None) -> np.ndarray:
    """∂(P_t(ρ) x)/∂ρ (6×6; only the ψ columns are non-zero); C, S: :func:`_C_S` of ρ's angles
    when the caller has them."""
    p1, p2 = rho[3:5].tolist()
    if C is None:
        C, S = _C_S(rho[3:])
    c1, s1 = math.cos(p1), math.sin(p1)
    c2, s2 = math.cos(p2), math.sin(p2)
    D = np.zeros((6, 6))
    # d(C x_v) = −(S dψ) × (C x_v) = (C x_v)^× S dψ
    D[:3, 3:] = _sk(C.dot(x[:3])).dot(S)
    x1, x2 = x[4:6].tolist()
    D[3:, 3] = (0.0, -s1 * x1 + c1 * c2 * x2, -c1 * x1 - s1 * c2 * x2)
    D[3:, 4] = (-c2 * x2, -s1 * s2 * x2, -c1 * s2 * x2)
    return D


def _wrap_angles(e) -> np.ndarray:
    """Angle components (3:6) of a ρ difference wrapped into (−π, π]."""
    e = e.copy()
    e[3:] = -np.remainder(-e[3:] + np.pi, 2.0 * np.pi) + np.pi
    return e


# ============================================================================ regressor
def mass_times(nu) -> np.ndarray:
    """Y(ν) (6×10) with M_t(a) ν = Y(ν) a for every a (a ordered as ``Payload.params``).

    M_t ν = col{m_t v − c_t × ω, c_t × v + J_t ω} for ν = col{v, ω} (eq. 5).
    """
    v0, v1, v2, w0, w1, w2 = np.asarray(nu, dtype=float).tolist()
    # columns: m_t | c_t (−c × ω = ω × c; c × v = −v × c) | j_t = [J11, J22, J33, J12, J13, J23]
    return np.array(
        (
            (v0, 0.0, -w2, w1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
            (v1, w2, 0.0, -w0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
            (v2, -w1, w0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
            (0.0, 0.0, v2, -v1, w0, 0.0, 0.0, w1, w2, 0.0),
            (0.0, -v2, 0.0, v0, 0.0, w1, 0.0, w0, 0.0, w2),
            (0.0, v1, -v0, 0.0, 0.0, 0.0, w2, 0.0, w0, w1),
        )
    )


def cross_op_right(x) -> np.ndarray:
    """X̄(x) (6×6) with ν^⊗ x = X̄(x) ν for every ν (eq. 4 read as linear in ν).

    For x = col{f, n}: ν^⊗ x = col{ω × f, v × f + ω × n}, hence X̄ = [[0, −f^×], [−f^×, −n^×]].
    """
    f0, f1, f2, n0, n1, n2 = np.asarray(x, dtype=float).tolist()
    return np.array(
        (
            (0.0, 0.0, 0.0, 0.0, f2, -f1),
            (0.0, 0.0, 0.0, -f2, 0.0, f0),
            (0.0, 0.0, 0.0, f1, -f0, 0.0),
            (0.0, f2, -f1, 0.0, n2, -n1),
            (-f2, 0.0, f0, -n2, 0.0, n0),
            (f1, -f0, 0.0, n1, -n0, 0.0),
        )
    )


def regressor(nu_r_dot, nu_r, nu_t) -> np.ndarray:
    """The payload regressor W(ν̇_r, ν_r, ν_t) (6×10) of eq. (9):

        W(ν̇_r, ν_r, ν_t) a = M_t ν̇_r + ν_r^⊗ M_t ν_t

    exactly, for a = col{m_t, c_t, j_t} ordered as :attr:`flexpin.Payload.params`.

    Parameters
    ----------
    nu_r_dot, nu_r, nu_t : array_like (6,)
        Body-frame twists col{v, ω} (m/s, rad/s) and the derivative of the first.

    Returns
    -------
    W : ndarray (6, 10)
    """
    nu_r_dot = vector(nu_r_dot, 6, "nu_r_dot")
    nu_r = vector(nu_r, 6, "nu_r")
    nu_t = vector(nu_t, 6, "nu_t")
    return _regressor(nu_r_dot, nu_r, nu_t)


def _regressor(nu_r_dot, nu_r, nu_t) -> np.ndarray:
    return mass_times(nu_r_dot) + cross_op(nu_r) @ mass_times(nu_t)


def _M_apply(a, nu) -> np.ndarray:
    """M_t(a) ν = col{m v − c × ω, c × v + J ω} without forming M_t (hot path)."""
    m, c0, c1, c2, J11, J22, J33, J12, J13, J23 = _floats(a)
    v0, v1, v2, w0, w1, w2 = _floats(nu)
    return np.array(
        [
            m * v0 - (c1 * w2 - c2 * w1),
            m * v1 - (c2 * w0 - c0 * w2),
            m * v2 - (c0 * w1 - c1 * w0),
            c1 * v2 - c2 * v1 + J11 * w0 + J12 * w1 + J13 * w2,
            c2 * v0 - c0 * v2 + J12 * w0 + J22 * w1 + J23 * w2,
            c0 * v1 - c1 * v0 + J13 * w0 + J23 * w1 + J33 * w2,
        ]
    )


def _Yt_apply(nu, u) -> np.ndarray:
    """Y(ν)ᵀ u (10,) without forming Y: col{v·u₁, u₁ × ω + v × u₂, Ω(ω)ᵀ u₂}."""
    v0, v1, v2, w0, w1, w2 = _floats(nu)
    a0, a1, a2, b0, b1, b2 = _floats(u)
    return np.array(
        [
            v0 * a0 + v1 * a1 + v2 * a2,
            a1 * w2 - a2 * w1 + v1 * b2 - v2 * b1,
            a2 * w0 - a0 * w2 + v2 * b0 - v0 * b2,
            a0 * w1 - a1 * w0 + v0 * b1 - v1 * b0,
            w0 * b0,
            w1 * b1,
            w2 * b2,
            w1 * b0 + w0 * b1,
            w2 * b0 + w0 * b2,
            w2 * b1 + w1 * b2,
        ]
    )


def _crossT_apply(nu, u) -> np.ndarray:
    """(ν^⊗)ᵀ u = col{u₂ × v + u₁ × ω, u₂ × ω} for ν = col{v, ω}, u = col{u₁, u₂}."""
    v0, v1, v2, w0, w1, w2 = _floats(nu)
    a0, a1, a2, b0, b1, b2 = _floats(u)
    return np.array(
        [
            b1 * v2 - b2 * v1 + a1 * w2 - a2 * w1,
            b2 * v0 - b0 * v2 + a2 * w0 - a0 * w2,
            b0 * v1 - b1 * v0 + a0 * w1 - a1 * w0,
            b1 * w2 - b2 * w1,
            b2 * w0 - b0 * w2,
            b0 * w1 - b1 * w0,
        ]
    )


def _cross_apply(nu, x) -> np.ndarray:
    """ν^⊗ x = col{ω × f, v × f + ω × n} for x = col{f, n} (eq. 4)."""
    v0, v1, v2, w0, w1, w2 = _floats(nu)
    f0, f1, f2, n0, n1, n2 = _floats(x)
    a0, a1, a2 = w1 * f2 - w2 * f1, w2 * f0 - w0 * f2, w0 * f1 - w1 * f0
    return np.array(
        [
            a0,
            a1,
            a2,
            v1 * f2 - v2 * f1 + w1 * n2 - w2 * n1,
            v2 * f0 - v0 * f2 + w2 * n0 - w0 * n2,
            v0 * f1 - v1 * f0 + w0 * n1 - w1 * n0,
        ]
    )


_EMPTY = np.zeros(0)
