"""3-vector, rotation and point-motion helpers of the chain kernels (:mod:`flexpin._kernels.chain`).

3-vectors are tuples (stack values in numba: no allocation in the inner loops); a rotation is a
9-tuple in row-major order.  Every function is ``forceinline=True``: numba compiles it once per
signature and marks it ``alwaysinline``, so LLVM copies it into each caller, which keeps its
temporaries in registers.  (numba's own ``inline="always"`` gives the same machine code but inlines
numba IR and types it again at every call site: with the hundreds of calls of the chain kernels
that cost most of their compilation, ``inverse_dynamics`` 15.4 s against 3.1 s now, ``mass_matrix``
8.6 against 4.4 s, on a cold cache of the 2-core machine.)
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


# ============================================================================ 3-vector helpers
# 3-vectors are tuples (stack values in numba: no allocation in the inner loops)
@njit(cache=True, forceinline=True)
def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@njit(cache=True, forceinline=True)
def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@njit(cache=True, forceinline=True)
def _add(a, b):
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


@njit(cache=True, forceinline=True)
def _sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


@njit(cache=True, forceinline=True)
def _scale(s, a):
    return (s * a[0], s * a[1], s * a[2])


@njit(cache=True, forceinline=True)
def _mv(R, a):
    """R a for a 3×3 array R (an inertia; rotations are 9-tuples, see :func:`_rv`)."""
    return (
        R[0, 0] * a[0] + R[0, 1] * a[1] + R[0, 2] * a[2],
        R[1, 0] * a[0] + R[1, 1] * a[1] + R[1, 2] * a[2],
        R[2, 0] * a[0] + R[2, 1] * a[1] + R[2, 2] * a[2],
    )


@njit(cache=True, forceinline=True)
def _vec(x, i):
    return (x[i, 0], x[i, 1], x[i, 2])


# 3×3 rotations are 9-tuples, row-major (stack values too: composing and applying them in the
# chain loops allocates nothing and keeps them in registers)
_I9 = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)


@njit(cache=True, forceinline=True)
def _r9(X, i):
    """X[i] of an (n, 3, 3) array as a 9-tuple."""
    return (X[i, 0, 0], X[i, 0, 1], X[i, 0, 2], X[i, 1, 0], X[i, 1, 1], X[i, 1, 2], X[i, 2, 0], X[i, 2, 1], X[i, 2, 2])


@njit(cache=True, forceinline=True)
def _m9(X):
    """A 3×3 array as a 9-tuple."""
    return (X[0, 0], X[0, 1], X[0, 2], X[1, 0], X[1, 1], X[1, 2], X[2, 0], X[2, 1], X[2, 2])


@njit(cache=True, forceinline=True)
def _rr(A, B):
    """A B."""
    return (
        A[0] * B[0] + A[1] * B[3] + A[2] * B[6],
        A[0] * B[1] + A[1] * B[4] + A[2] * B[7],
        A[0] * B[2] + A[1] * B[5] + A[2] * B[8],
        A[3] * B[0] + A[4] * B[3] + A[5] * B[6],
        A[3] * B[1] + A[4] * B[4] + A[5] * B[7],
        A[3] * B[2] + A[4] * B[5] + A[5] * B[8],
        A[6] * B[0] + A[7] * B[3] + A[8] * B[6],
        A[6] * B[1] + A[7] * B[4] + A[8] * B[7],
        A[6] * B[2] + A[7] * B[5] + A[8] * B[8],
    )


@njit(cache=True, forceinline=True)
def _rv(R, a):
    """R a."""
    return (
        R[0] * a[0] + R[1] * a[1] + R[2] * a[2],
        R[3] * a[0] + R[4] * a[1] + R[5] * a[2],
        R[6] * a[0] + R[7] * a[1] + R[8] * a[2],
    )


@njit(cache=True, forceinline=True)
def _rtv(R, a):
    """Rᵀ a."""
    return (
        R[0] * a[0] + R[3] * a[1] + R[6] * a[2],
        R[1] * a[0] + R[4] * a[1] + R[7] * a[2],
        R[2] * a[0] + R[5] * a[1] + R[8] * a[2],
    )


@njit(cache=True, forceinline=True)
def _put9(X, i, R):
    """X[i, :] = R for an (n, 9) array."""
    for c in range(9):
        X[i, c] = R[c]


@njit(cache=True, forceinline=True)
def _get9(X, i):
    return (X[i, 0], X[i, 1], X[i, 2], X[i, 3], X[i, 4], X[i, 5], X[i, 6], X[i, 7], X[i, 8])


@njit(cache=True, forceinline=True)
def _array33(R):
    out = np.empty((3, 3))
    for r in range(3):
        for c in range(3):
            out[r, c] = R[3 * r + c]
    return out


@njit(cache=True, forceinline=True)
def _axis_rotation(ax, qi):
    """Rotation about the unit axis ``ax`` by qi."""
    c, s = math.cos(qi), math.sin(qi)
    x, y, z = ax[0], ax[1], ax[2]
    t = 1.0 - c
    return (
        c + x * x * t,
        x * y * t - z * s,
        x * z * t + y * s,
        y * x * t + z * s,
        c + y * y * t,
        y * z * t - x * s,
        z * x * t - y * s,
        z * y * t + x * s,
        c + z * z * t,
    )


@njit(cache=True, forceinline=True)
def _modal(S, k, r, off, nm, q):
    """(S_k q_e)[r] for shapes S[k] (3 × NM)."""
    acc = 0.0
    for j in range(nm):
        acc += S[k, r, j] * q[off + j]
    return acc


@njit(cache=True, forceinline=True)
def _section(tz, ty):
    """(c_x, c_y, ∂c_x/∂ϑ_z, ∂c_x/∂ϑ_y, ∂c_y/∂ϑ_z) of the ZYX section rotation (beam frame)."""
    cz, sz, cy, sy = math.cos(tz), math.sin(tz), math.cos(ty), math.sin(ty)
    cx_ = (cz * cy, sz * cy, -sy)
    cy_ = (-sz, cz, 0.0)
    return cx_, cy_, (-sz * cy, cz * cy, 0.0), (-cz * sy, -sz * sy, -cy), (-cz, -sz, 0.0)


@njit(cache=True, forceinline=True)
def _section_motion(S3, k, off, nm, q, v, a):
    """Relative angular velocity w and acceleration ẇ (beam frame) and c_x, c_y of a section."""
    tx, ty, tz = _modal(S3, k, 0, off, nm, q), _modal(S3, k, 1, off, nm, q), _modal(S3, k, 2, off, nm, q)
    dx, dy, dz = _modal(S3, k, 0, off, nm, v), _modal(S3, k, 1, off, nm, v), _modal(S3, k, 2, off, nm, v)
    ax, ay, az = _modal(S3, k, 0, off, nm, a), _modal(S3, k, 1, off, nm, a), _modal(S3, k, 2, off, nm, a)
    cx_, cy_, dcx_z, dcx_y, dcy_z = _section(tz, ty)
    w = (cx_[0] * dx + cy_[0] * dy, cx_[1] * dx + cy_[1] * dy, cx_[2] * dx + dz)
    # ẇ = ϑ̇_x ċ_x + ϑ̇_y ċ_y + c ϑ̈,  ċ_x = ϑ̇_z ∂c_x/∂ϑ_z + ϑ̇_y ∂c_x/∂ϑ_y,  ċ_y = ϑ̇_z ∂c_y/∂ϑ_z
    wd = (
        dx * (dz * dcx_z[0] + dy * dcx_y[0]) + dy * dz * dcy_z[0] + cx_[0] * ax + cy_[0] * ay,
        dx * (dz * dcx_z[1] + dy * dcx_y[1]) + dy * dz * dcy_z[1] + cx_[1] * ax + cy_[1] * ay,
        dx * dy * dcx_y[2] + cx_[2] * ax + az,
    )
    return w, wd, cx_, cy_, (tx, ty, tz)


@njit(cache=True, forceinline=True)
def _zyx(tx, ty, tz):
    """R_z(tz) R_y(ty) R_x(tx)."""
    cz, sz, cy, sy, cx, sx = math.cos(tz), math.sin(tz), math.cos(ty), math.sin(ty), math.cos(tx), math.sin(tx)
    return (
        cz * cy,
        cz * sy * sx - sz * cx,
        cz * sy * cx + sz * sx,
        sz * cy,
        sz * sy * sx + cz * cx,
        sz * sy * cx - cz * sx,
        -sy,
        cy * sx,
        cy * cx,
    )


@njit(cache=True, forceinline=True)
def _point_motion(vel, acc, w, al, d, udw, uaw):
    """Velocity and acceleration of a point at d (world offset from a frame origin moving with
    (vel, acc) and angular (w, al)) that moves relative to the frame with udw, uaw (world)."""
    vp = _add(_add(vel, _cross(w, d)), udw)
    ap = _add(_add(_add(acc, _cross(al, d)), _cross(w, _cross(w, d))), _add(_scale(2.0, _cross(w, udw)), uaw))
    return vp, ap


@njit(cache=True, forceinline=True)
def _modal3(S, k, off, nm, x):
    """(S_k x_e) as a 3-tuple."""
    return (_modal(S, k, 0, off, nm, x), _modal(S, k, 1, off, nm, x), _modal(S, k, 2, off, nm, x))


@njit(cache=True, forceinline=True)
def _rigid_wrench(R, m, c, Ic, acc, al, w):
    """(F, N about the frame origin) of a rigid body (mass m, centre c and inertia Ic in frame R)."""
    r = _rv(R, c)
    F = _scale(m, _add(_add(acc, _cross(al, r)), _cross(w, _cross(w, r))))
    N = _add(_rv(R, _mv(Ic, _rtv(R, al))), _cross(w, _rv(R, _mv(Ic, _rtv(R, w)))))
    return F, _add(N, _cross(r, F))


@njit(cache=True, forceinline=True)
def _set(X, i, a):
    X[i, 0], X[i, 1], X[i, 2] = a[0], a[1], a[2]
