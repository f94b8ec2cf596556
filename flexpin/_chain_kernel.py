"""Compiled dynamics of a serial chain with assumed-modes links (the truth model's fast path).

:class:`flexpin.arm.FlexibleArm` builds its dynamics from a fine Pinocchio model — each beam a
chain of Gauss-station point bodies on 6-dof joints — and projects it onto the modal
coordinates (M = Tᵀ M_fine T).  That is exact and general, but a 114-dof model and its
projection per evaluation.  This module computes the *same* Lagrangian dynamics (same
stations, same weights, same ZYX section-rotation kinematics, same tip attachment) directly in
the 18 coordinates q = col{θ, q_e}, in one compiled call:

* :func:`inverse_dynamics` — recursive Newton–Euler in the world frame: a forward pass of
  joint-frame, station and tip-frame velocities and accelerations, then a backward pass of
  subtree wrenches projected on each coordinate's partial velocities (Kane's form):
  τ_i = z_i · n_i for a revolute joint, Q_j = Σ_k F_k·∂v_k/∂q̇_j + N_k·∂ω_k/∂q̇_j + (tip wrench)·∂(tip
  twist)/∂q̇_j for a modal coordinate.  It also returns the end-effector placement and LOCAL
  twist.
* :func:`mass_matrix` — M = Σ_b J_bᵀ I_b J_b over the rigid bodies and station bodies, with the
  body Jacobians built recursively.

Kinematics of a flexible link on joint frame (R_i, p_i) with constant beam rotation B (beam
x axis along the link): station k sits at p_i + R_i B (x_k e_x + Φ_k q_e) and its section is
rotated by R_z(ϑ_z) R_y(ϑ_y) R_x(ϑ_x), ϑ = Θ_k q_e (exactly the fine model's Translation–RZ–RY–RX
joint chain), so its angular velocity relative to the beam is
w = c_x ϑ̇_x + c_y ϑ̇_y + c_z ϑ̇_z with c_z = e_z, c_y = R_z e_y, c_x = R_z R_y e_x; the station is
a point mass m_k with polar inertia J_k about its section normal c_x.  The tip frame is the
same construction at x = L (massless unless a body is attached there), and the outboard
joint hangs from it.

The tests compare every output with the fine Pinocchio model (M, h, RNEA, tip placement and
twist) to round-off.  Supported: serial chains of 1-dof revolute/prismatic joints (any axis);
:func:`chain_data` returns None for anything else and the arm keeps its Pinocchio path.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import pinocchio as pin
from ._jit import njit

from ._jit_cache import ensure_fresh

ensure_fresh()   # numba's cache does not see edits of called functions in other modules


class ChainData(NamedTuple):
    """Arrays describing the chain (built by :func:`chain_data`; read by the kernels)."""

    jtype: np.ndarray      #: (nj,) 0 revolute, 1 prismatic
    axis: np.ndarray       #: (nj, 3) joint axis in its frame
    relR: np.ndarray       #: (nj, 3, 3) joint placement in the parent's outboard frame
    relp: np.ndarray       #: (nj, 3)
    bm: np.ndarray         #: (nj,) rigid body mass on joint i (residual for a flexible link)
    bc: np.ndarray         #: (nj, 3) its centre of mass in joint frame i
    bI: np.ndarray         #: (nj, 3, 3) its inertia about the centre of mass, joint frame i
    flex: np.ndarray       #: (nj,) index of the flexible link carried by joint i, or -1
    B: np.ndarray          #: (nl, 3, 3) beam frame rotation in the joint frame
    off: np.ndarray        #: (nl,) first elastic coordinate of the link in q
    nmod: np.ndarray       #: (nl,) number of modes
    nst: np.ndarray        #: (nl,) number of stations
    xs: np.ndarray         #: (nl, S) station positions along the beam
    ms: np.ndarray         #: (nl, S) station masses
    Js: np.ndarray         #: (nl, S) station polar inertias
    Phi: np.ndarray        #: (nl, S, 3, NM) displacement shapes at the stations (beam frame)
    Th: np.ndarray         #: (nl, S, 3, NM) section rotation shapes (about beam x, y, z)
    Lt: np.ndarray         #: (nl,) beam length (tip station)
    PhiL: np.ndarray       #: (nl, 3, NM) tip displacement shapes
    ThL: np.ndarray        #: (nl, 3, NM) tip rotation shapes
    tm: np.ndarray         #: (nl,) mass of a body attached to the tip frame (usually 0)
    tc: np.ndarray         #: (nl, 3)
    tI: np.ndarray         #: (nl, 3, 3)
    ee: np.ndarray         #: (2,) [joint index carrying the end-effector frame, 1 if on its tip]
    eeR: np.ndarray        #: (3, 3) end-effector placement in that (joint or tip) frame
    eep: np.ndarray        #: (3,)
    nq: int


class RigidChain(NamedTuple):
    """The fields of a :class:`ChainData` that the rigid-chain kernels read
    (:func:`rigid_placement_and_jacobian`, :func:`rigid_ee_motion`), built by :func:`rigid_view`.

    A compiled function that takes a NamedTuple of arrays counts a reference to each of them on
    entry and exit (numba's reference counting: two atomic operations per array and call).  The
    packed laws hand their rigid chains to those kernels several times per closed-loop
    evaluation: 7 arrays instead of ChainData's 26."""

    jtype: np.ndarray
    axis: np.ndarray
    relR: np.ndarray
    relp: np.ndarray
    ee: np.ndarray
    eeR: np.ndarray
    eep: np.ndarray
    nq: int


def rigid_view(cd: ChainData) -> RigidChain:
    """The :class:`RigidChain` of a chain without flexible links (the same arrays, not copies)."""
    if cd.flex.size and int(cd.flex.max()) >= 0:
        raise ValueError("rigid_view: the chain has flexible links")
    return RigidChain(cd.jtype, cd.axis, cd.relR, cd.relp, cd.ee, cd.eeR, cd.eep, cd.nq)


_REVOLUTE = {"JointModelRX": (0, (1.0, 0.0, 0.0)), "JointModelRY": (0, (0.0, 1.0, 0.0)),
             "JointModelRZ": (0, (0.0, 0.0, 1.0)), "JointModelPX": (1, (1.0, 0.0, 0.0)),
             "JointModelPY": (1, (0.0, 1.0, 0.0)), "JointModelPZ": (1, (0.0, 0.0, 1.0))}


def _joint_kind(jm) -> tuple[int, np.ndarray] | None:
    name = jm.shortname()
    if name in _REVOLUTE:
        kind, ax = _REVOLUTE[name]
        return kind, np.array(ax)
    if name in ("JointModelRevoluteUnaligned", "JointModelPrismaticUnaligned"):
        ax = np.asarray(jm.extract().axis, dtype=float)
        return (0 if "Revolute" in name else 1), ax / np.linalg.norm(ax)
    return None


def chain_data(arm) -> ChainData | None:
    """Pack a :class:`~flexpin.arm.FlexibleArm` for the kernels; None when its structure is not
    a serial chain of 1-dof revolute/prismatic joints (the Pinocchio path is used then)."""
    return _pack(arm.urdf_model, arm.model, arm.links, arm.ee_id, int(arm.nq))


def rigid_chain_data(model: pin.Model, ee_frame_id: int) -> ChainData | None:
    """Pack a rigid Pinocchio model (e.g. :class:`~flexpin.kinematics.RigidKinematics`' model)
    with its end-effector frame; None when it is not a serial chain of 1-dof joints."""
    return _pack(model, model, [], ee_frame_id, int(model.nv))


def _pack(rm: pin.Model, fm: pin.Model, links, ee_id: int, nq: int) -> ChainData | None:
    """rm: the rigid (URDF) model whose joints are the chain; fm: the model the joint placements,
    inertias and frames are read from (the fine model of a flexible arm, or rm itself)."""
    nj = rm.njoints - 1
    if nj < 1 or any(rm.parents[j] != j - 1 for j in range(1, rm.njoints)):
        return None
    kinds = [_joint_kind(rm.joints[j]) for j in range(1, rm.njoints)]
    if any(k is None for k in kinds):
        return None
    fine_id = {j: fm.getJointId(rm.names[j]) for j in range(1, rm.njoints)}
    link_of = {lk.rigid_joint: (i, lk) for i, lk in enumerate(links)}
    nl = len(links)
    S = max([len(lk.stations) for lk in links], default=1)
    NM = max([lk.beam.n_modes for lk in links], default=1)
    jtype = np.array([k[0] for k in kinds], dtype=np.int64)
    axis = np.array([k[1] for k in kinds])
    relR = np.zeros((nj, 3, 3))
    relp = np.zeros((nj, 3))
    bm = np.zeros(nj)
    bc = np.zeros((nj, 3))
    bI = np.zeros((nj, 3, 3))
    flex = np.full(nj, -1, dtype=np.int64)
    B = np.zeros((max(nl, 1), 3, 3))
    off = np.zeros(max(nl, 1), dtype=np.int64)
    nmod = np.zeros(max(nl, 1), dtype=np.int64)
    nst = np.zeros(max(nl, 1), dtype=np.int64)
    xs = np.zeros((max(nl, 1), S))
    ms = np.zeros((max(nl, 1), S))
    Js = np.zeros((max(nl, 1), S))
    Phi = np.zeros((max(nl, 1), S, 3, NM))
    Th = np.zeros((max(nl, 1), S, 3, NM))
    Lt = np.zeros(max(nl, 1))
    PhiL = np.zeros((max(nl, 1), 3, NM))
    ThL = np.zeros((max(nl, 1), 3, NM))
    tm = np.zeros(max(nl, 1))
    tc = np.zeros((max(nl, 1), 3))
    tI = np.zeros((max(nl, 1), 3, 3))

    def put_inertia(I: pin.Inertia, m_out, c_out, I_out, i):
        m_out[i] = I.mass
        c_out[i] = I.lever
        I_out[i] = I.inertia

    for j in range(1, rm.njoints):
        i = j - 1
        jp = fm.jointPlacements[fine_id[j]]   # in the parent's outboard frame (tip frame if flexible)
        relR[i], relp[i] = jp.rotation, jp.translation
        put_inertia(fm.inertias[fine_id[j]], bm, bc, bI, i)
        if j in link_of:
            l, lk = link_of[j]
            flex[i] = l
            B[l] = lk.beam_placement.rotation
            off[l] = lk.coord_slice.start
            nmod[l] = lk.beam.n_modes
            nst[l] = len(lk.stations)
            for k, (first, x) in enumerate(zip(lk.node_joints, lk.stations)):
                body = fm.inertias[first + 3]          # the station body sits on the RX joint
                xs[l, k], ms[l, k], Js[l, k] = x, body.mass, body.inertia[0, 0]
                if np.linalg.norm(body.lever) > 0 or abs(body.inertia[1, 1]) + abs(body.inertia[2, 2]) > 0:
                    return None
            P, T = lk.beam.shapes(lk.stations)
            Phi[l, :len(lk.stations), :, :lk.beam.n_modes] = P
            Th[l, :len(lk.stations), :, :lk.beam.n_modes] = T
            Lt[l] = lk.beam.length
            P, T = lk.beam.shapes([lk.beam.length])
            PhiL[l, :, :lk.beam.n_modes] = P[0]
            ThL[l, :, :lk.beam.n_modes] = T[0]
            put_inertia(fm.inertias[lk.tip_joint + 3], tm, tc, tI, l)
            tip_pl = fm.jointPlacements[lk.tip_joint]
            expect = lk.beam_placement * pin.SE3(np.eye(3), np.array([lk.beam.length, 0.0, 0.0]))
            if not tip_pl.isApprox(expect, 1e-12):
                return None
    # end-effector frame: on a joint frame or on a flexible link's tip frame
    ef = fm.frames[ee_id]
    pj = ef.parentJoint
    inv = {v: k for k, v in fine_id.items()}
    if pj in inv:
        ee = np.array([inv[pj] - 1, 0], dtype=np.int64)
    else:
        tips = {lk.tip_joint + 3: lk.rigid_joint for lk in links}
        if pj not in tips:
            return None
        ee = np.array([tips[pj] - 1, 1], dtype=np.int64)
    return ChainData(jtype, axis, relR, relp, bm, bc, bI, flex, B, off, nmod, nst, xs, ms, Js, Phi, Th,
                     Lt, PhiL, ThL, tm, tc, tI, ee, np.ascontiguousarray(ef.placement.rotation),
                     np.ascontiguousarray(ef.placement.translation), nq)


# ============================================================================ 3-vector helpers
# 3-vectors are tuples (stack values in numba: no allocation in the inner loops)
@njit(cache=True, inline="always")
def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@njit(cache=True, inline="always")
def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@njit(cache=True, inline="always")
def _add(a, b):
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


@njit(cache=True, inline="always")
def _sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


@njit(cache=True, inline="always")
def _scale(s, a):
    return (s * a[0], s * a[1], s * a[2])


@njit(cache=True, inline="always")
def _mv(R, a):
    """R a for a 3×3 array R (an inertia; rotations are 9-tuples, see :func:`_rv`)."""
    return (R[0, 0] * a[0] + R[0, 1] * a[1] + R[0, 2] * a[2],
            R[1, 0] * a[0] + R[1, 1] * a[1] + R[1, 2] * a[2],
            R[2, 0] * a[0] + R[2, 1] * a[1] + R[2, 2] * a[2])


@njit(cache=True, inline="always")
def _vec(x, i):
    return (x[i, 0], x[i, 1], x[i, 2])


# 3×3 rotations are 9-tuples, row-major (stack values too: composing and applying them in the
# chain loops allocates nothing and keeps them in registers)
_I9 = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)


@njit(cache=True, inline="always")
def _r9(X, i):
    """X[i] of an (n, 3, 3) array as a 9-tuple."""
    return (X[i, 0, 0], X[i, 0, 1], X[i, 0, 2], X[i, 1, 0], X[i, 1, 1], X[i, 1, 2], X[i, 2, 0], X[i, 2, 1],
            X[i, 2, 2])


@njit(cache=True, inline="always")
def _m9(X):
    """A 3×3 array as a 9-tuple."""
    return (X[0, 0], X[0, 1], X[0, 2], X[1, 0], X[1, 1], X[1, 2], X[2, 0], X[2, 1], X[2, 2])


@njit(cache=True, inline="always")
def _rr(A, B):
    """A B."""
    return (A[0] * B[0] + A[1] * B[3] + A[2] * B[6], A[0] * B[1] + A[1] * B[4] + A[2] * B[7],
            A[0] * B[2] + A[1] * B[5] + A[2] * B[8],
            A[3] * B[0] + A[4] * B[3] + A[5] * B[6], A[3] * B[1] + A[4] * B[4] + A[5] * B[7],
            A[3] * B[2] + A[4] * B[5] + A[5] * B[8],
            A[6] * B[0] + A[7] * B[3] + A[8] * B[6], A[6] * B[1] + A[7] * B[4] + A[8] * B[7],
            A[6] * B[2] + A[7] * B[5] + A[8] * B[8])


@njit(cache=True, inline="always")
def _rv(R, a):
    """R a."""
    return (R[0] * a[0] + R[1] * a[1] + R[2] * a[2], R[3] * a[0] + R[4] * a[1] + R[5] * a[2],
            R[6] * a[0] + R[7] * a[1] + R[8] * a[2])


@njit(cache=True, inline="always")
def _rtv(R, a):
    """Rᵀ a."""
    return (R[0] * a[0] + R[3] * a[1] + R[6] * a[2], R[1] * a[0] + R[4] * a[1] + R[7] * a[2],
            R[2] * a[0] + R[5] * a[1] + R[8] * a[2])


@njit(cache=True, inline="always")
def _put9(X, i, R):
    """X[i, :] = R for an (n, 9) array."""
    for c in range(9):
        X[i, c] = R[c]


@njit(cache=True, inline="always")
def _get9(X, i):
    return (X[i, 0], X[i, 1], X[i, 2], X[i, 3], X[i, 4], X[i, 5], X[i, 6], X[i, 7], X[i, 8])


@njit(cache=True, inline="always")
def _array33(R):
    out = np.empty((3, 3))
    for r in range(3):
        for c in range(3):
            out[r, c] = R[3 * r + c]
    return out


@njit(cache=True, inline="always")
def _axis_rotation(ax, qi):
    """Rotation about the unit axis ``ax`` by qi."""
    c, s = math.cos(qi), math.sin(qi)
    x, y, z = ax[0], ax[1], ax[2]
    t = 1.0 - c
    return (c + x * x * t, x * y * t - z * s, x * z * t + y * s,
            y * x * t + z * s, c + y * y * t, y * z * t - x * s,
            z * x * t - y * s, z * y * t + x * s, c + z * z * t)


@njit(cache=True, inline="always")
def _modal(S, k, r, off, nm, q):
    """(S_k q_e)[r] for shapes S[k] (3 × NM)."""
    acc = 0.0
    for j in range(nm):
        acc += S[k, r, j] * q[off + j]
    return acc


@njit(cache=True, inline="always")
def _section(tz, ty):
    """(c_x, c_y, ∂c_x/∂ϑ_z, ∂c_x/∂ϑ_y, ∂c_y/∂ϑ_z) of the ZYX section rotation (beam frame)."""
    cz, sz, cy, sy = math.cos(tz), math.sin(tz), math.cos(ty), math.sin(ty)
    cx_ = (cz * cy, sz * cy, -sy)
    cy_ = (-sz, cz, 0.0)
    return cx_, cy_, (-sz * cy, cz * cy, 0.0), (-cz * sy, -sz * sy, -cy), (-cz, -sz, 0.0)


@njit(cache=True, inline="always")
def _section_motion(S3, k, off, nm, q, v, a):
    """Relative angular velocity w and acceleration ẇ (beam frame) and c_x, c_y of a section."""
    tx, ty, tz = _modal(S3, k, 0, off, nm, q), _modal(S3, k, 1, off, nm, q), _modal(S3, k, 2, off, nm, q)
    dx, dy, dz = _modal(S3, k, 0, off, nm, v), _modal(S3, k, 1, off, nm, v), _modal(S3, k, 2, off, nm, v)
    ax, ay, az = _modal(S3, k, 0, off, nm, a), _modal(S3, k, 1, off, nm, a), _modal(S3, k, 2, off, nm, a)
    cx_, cy_, dcx_z, dcx_y, dcy_z = _section(tz, ty)
    w = (cx_[0] * dx + cy_[0] * dy, cx_[1] * dx + cy_[1] * dy, cx_[2] * dx + dz)
    # ẇ = ϑ̇_x ċ_x + ϑ̇_y ċ_y + c ϑ̈,  ċ_x = ϑ̇_z ∂c_x/∂ϑ_z + ϑ̇_y ∂c_x/∂ϑ_y,  ċ_y = ϑ̇_z ∂c_y/∂ϑ_z
    wd = (dx * (dz * dcx_z[0] + dy * dcx_y[0]) + dy * dz * dcy_z[0] + cx_[0] * ax + cy_[0] * ay,
          dx * (dz * dcx_z[1] + dy * dcx_y[1]) + dy * dz * dcy_z[1] + cx_[1] * ax + cy_[1] * ay,
          dx * dy * dcx_y[2] + cx_[2] * ax + az)
    return w, wd, cx_, cy_, (tx, ty, tz)


@njit(cache=True, inline="always")
def _zyx(tx, ty, tz):
    """R_z(tz) R_y(ty) R_x(tx)."""
    cz, sz, cy, sy, cx, sx = math.cos(tz), math.sin(tz), math.cos(ty), math.sin(ty), math.cos(tx), math.sin(tx)
    return (cz * cy, cz * sy * sx - sz * cx, cz * sy * cx + sz * sx,
            sz * cy, sz * sy * sx + cz * cx, sz * sy * cx - cz * sx,
            -sy, cy * sx, cy * cx)


@njit(cache=True, inline="always")
def _point_motion(vel, acc, w, al, d, udw, uaw):
    """Velocity and acceleration of a point at d (world offset from a frame origin moving with
    (vel, acc) and angular (w, al)) that moves relative to the frame with udw, uaw (world)."""
    vp = _add(_add(vel, _cross(w, d)), udw)
    ap = _add(_add(_add(acc, _cross(al, d)), _cross(w, _cross(w, d))),
              _add(_scale(2.0, _cross(w, udw)), uaw))
    return vp, ap


@njit(cache=True, inline="always")
def _modal3(S, k, off, nm, x):
    """(S_k x_e) as a 3-tuple."""
    return (_modal(S, k, 0, off, nm, x), _modal(S, k, 1, off, nm, x), _modal(S, k, 2, off, nm, x))


@njit(cache=True, inline="always")
def _rigid_wrench(R, m, c, Ic, acc, al, w):
    """(F, N about the frame origin) of a rigid body (mass m, centre c and inertia Ic in frame R)."""
    r = _rv(R, c)
    F = _scale(m, _add(_add(acc, _cross(al, r)), _cross(w, _cross(w, r))))
    N = _add(_rv(R, _mv(Ic, _rtv(R, al))), _cross(w, _rv(R, _mv(Ic, _rtv(R, w)))))
    return F, _add(N, _cross(r, F))


@njit(cache=True, inline="always")
def _set(X, i, a):
    X[i, 0], X[i, 1], X[i, 2] = a[0], a[1], a[2]


@njit(cache=True, inline="always")
def _joint_frame(cd, i, qi, Rpar):
    """Frame of joint i hanging from its parent's outboard frame (rotation Rpar): (R, z, d), its
    rotation, the joint axis and the joint origin's offset from the parent's origin (world)."""
    Rt = _rr(Rpar, _r9(cd.relR, i))
    ax = _vec(cd.axis, i)
    z = _rv(Rt, ax)
    d = _rv(Rpar, _vec(cd.relp, i))
    if cd.jtype[i] == 0:          # revolute
        return _rr(Rt, _axis_rotation(ax, qi)), z, d
    return Rt, z, _add(d, _scale(qi, z))   # prismatic: the origin slides along z


@njit(cache=True, inline="always")
def _joint_motion(kind, z, d, vi, ai, vo, aco, wo, alo):
    """(v, a, ω, α) of a joint frame's origin from its parent's (vo, aco, wo, alo), for the joint
    rate vi and acceleration ai (see :func:`_joint_frame` for z, d)."""
    zero = (0.0, 0.0, 0.0)
    if kind == 0:
        vel, acc = _point_motion(vo, aco, wo, alo, d, zero, zero)
        return vel, acc, _add(wo, _scale(vi, z)), _add(_add(alo, _cross(wo, _scale(vi, z))), _scale(ai, z))
    vel, acc = _point_motion(vo, aco, wo, alo, d, _scale(vi, z), _scale(ai, z))
    return vel, acc, wo, alo


@njit(cache=True, inline="always")
def _ee_motion(cd, Rf, pf, wf, vf):
    """The end effector's rotation R, offset d from its frame's origin (world), position and
    LOCAL twist ν = [Rᵀ(v + ω × d), Rᵀω] from its frame's (Rf, pf, ωf, vf): the one arithmetic
    of :func:`inverse_dynamics` and :func:`tip_motion` (equal bit for bit)."""
    R9 = _rr(Rf, _m9(cd.eeR))
    d = _rv(Rf, (cd.eep[0], cd.eep[1], cd.eep[2]))
    p_ee = np.empty(3)
    p_ee[0], p_ee[1], p_ee[2] = pf[0] + d[0], pf[1] + d[1], pf[2] + d[2]
    v_ee = _rtv(R9, _add(vf, _cross(wf, d)))
    w_ee = _rtv(R9, wf)
    nu = np.empty(6)
    nu[0], nu[1], nu[2] = v_ee
    nu[3], nu[4], nu[5] = w_ee
    return R9, d, p_ee, v_ee, w_ee, nu


@njit(cache=True)
def inverse_dynamics(cd, q, v, a):
    """Inertial generalised force M(q) a + h(q, v) (no gravity, K or D) and the end effector.

    Returns
    -------
    tau : (nq,)
        Joint forces, then the modal forces.
    R_ee, p_ee : (3, 3), (3,)
        World placement of the end-effector frame.
    nu_ee : (6,)
        Its LOCAL twist [v, ω] (as Pinocchio's ``getFrameVelocity(..., LOCAL)``).
    nu_dot_ee : (6,)
        Its LOCAL spatial acceleration (as ``getFrameAcceleration(..., LOCAL)``).
    """
    nj = cd.jtype.shape[0]
    tau = np.zeros(cd.nq)
    P = np.empty((nj, 3))         # joint origin and axis
    Z = np.empty((nj, 3))
    Po = np.empty((nj, 3))        # outboard origin (tip point of a flexible link)
    Rbw = np.empty((nj, 9))       # beam frame rotation of a flexible link
    fb = np.empty((nj, 3))        # wrench of the link's own bodies about its joint origin
    nb = np.empty((nj, 3))
    ft = np.zeros((nj, 3))        # wrench of a body on the tip frame, about the tip point
    nt = np.zeros((nj, 3))
    tcx = np.zeros((nj, 3))       # tip section axes c_x, c_y (beam frame)
    tcy = np.zeros((nj, 3))
    zero = (0.0, 0.0, 0.0)
    po, wo, vo, alo, aco = zero, zero, zero, zero, zero
    Rpar = _I9
    ie = cd.ee[0]
    ee_outboard = cd.ee[1] == 1 or cd.flex[ie] < 0
    Rf, pf, wf, vf, af, alf = _I9, zero, zero, zero, zero, zero    # the frame carrying the ee
    for i in range(nj):
        # ---- joint frame i hangs from the parent's outboard frame
        R, z, d = _joint_frame(cd, i, q[i], Rpar)
        vel, acc, w, al = _joint_motion(cd.jtype[i], z, d, v[i], a[i], vo, aco, wo, alo)
        p = _add(po, d)
        _set(P, i, p)
        _set(Z, i, z)
        # ---- the rigid body on joint i
        f_i, n_i = _rigid_wrench(R, cd.bm[i], cd.bc[i], cd.bI[i], acc, al, w)
        l = cd.flex[i]
        if l < 0:
            Ro = R
            pt, wt, vt, alt, act = p, w, vel, al, acc
        else:
            off, nm = cd.off[l], cd.nmod[l]
            Rb = _rr(R, _r9(cd.B, l))
            _put9(Rbw, i, Rb)
            Phi, Th = cd.Phi[l], cd.Th[l]
            # ---- stations: point mass m_k, polar inertia J_k about the section normal e = R_b c_x
            for k in range(cd.nst[l]):
                s = _modal3(Phi, k, off, nm, q)
                dk = _rv(Rb, (cd.xs[l, k] + s[0], s[1], s[2]))
                _, ak = _point_motion(vel, acc, w, al, dk, _rv(Rb, _modal3(Phi, k, off, nm, v)),
                                      _rv(Rb, _modal3(Phi, k, off, nm, a)))
                Fk = _scale(cd.ms[l, k], ak)
                wrel, wdrel, cxs, cys, _ = _section_motion(Th, k, off, nm, q, v, a)
                wr = _rv(Rb, wrel)
                wk = _add(w, wr)
                alk = _add(_add(al, _cross(w, wr)), _rv(Rb, wdrel))
                e = _rv(Rb, cxs)
                Jk = cd.Js[l, k]
                Nk = _add(_scale(Jk * _dot(e, alk), e), _scale(Jk * _dot(e, wk), _cross(wk, e)))
                f_i = _add(f_i, Fk)
                n_i = _add(n_i, _add(Nk, _cross(dk, Fk)))
                # modal forces: F·R_b Φ_j + N·R_b (c_x Θ_xj + c_y Θ_yj + e_z Θ_zj)
                Fb = _rtv(Rb, Fk)
                Nb = _rtv(Rb, Nk)
                nx, ny, nz = _dot(Nb, cxs), _dot(Nb, cys), Nb[2]
                for j in range(nm):
                    tau[off + j] += (Fb[0] * Phi[k, 0, j] + Fb[1] * Phi[k, 1, j] + Fb[2] * Phi[k, 2, j]
                                     + nx * Th[k, 0, j] + ny * Th[k, 1, j] + nz * Th[k, 2, j])
            # ---- tip frame
            s = _modal3(cd.PhiL, l, off, nm, q)
            dt_ = _rv(Rb, (cd.Lt[l] + s[0], s[1], s[2]))
            pt = _add(p, dt_)
            vt, act = _point_motion(vel, acc, w, al, dt_, _rv(Rb, _modal3(cd.PhiL, l, off, nm, v)),
                                    _rv(Rb, _modal3(cd.PhiL, l, off, nm, a)))
            wrel, wdrel, cxs, cys, th = _section_motion(cd.ThL, l, off, nm, q, v, a)
            wr = _rv(Rb, wrel)
            wt = _add(w, wr)
            alt = _add(_add(al, _cross(w, wr)), _rv(Rb, wdrel))
            Ro = _rr(Rb, _zyx(th[0], th[1], th[2]))
            _set(tcx, i, cxs)
            _set(tcy, i, cys)
            F, N = _rigid_wrench(Ro, cd.tm[l], cd.tc[l], cd.tI[l], act, alt, wt)
            _set(ft, i, F)
            _set(nt, i, N)
        if i == ie:
            if ee_outboard:
                Rf, pf, wf, vf, af, alf = Ro, pt, wt, vt, act, alt
            else:
                Rf, pf, wf, vf, af, alf = R, p, w, vel, acc, al
        _set(fb, i, f_i)
        _set(nb, i, n_i)
        _set(Po, i, pt)
        po, wo, vo, alo, aco = pt, wt, vt, alt, act
        Rpar = Ro
    # ---- backward pass: subtree wrench (f, n about the joint origin) projected on the partials
    fc = (0.0, 0.0, 0.0)
    nc = (0.0, 0.0, 0.0)
    pc = (0.0, 0.0, 0.0)
    for i in range(nj - 1, -1, -1):
        p = _vec(P, i)
        l = cd.flex[i]
        if l < 0:
            f = _add(_vec(fb, i), fc)
            n = _add(_add(_vec(nb, i), nc), _cross(_sub(pc, p), fc))
        else:
            off, nm = cd.off[l], cd.nmod[l]
            pt = _vec(Po, i)
            f_t = _add(_vec(ft, i), fc)
            n_t = _add(_add(_vec(nt, i), nc), _cross(_sub(pc, pt), fc))
            Rb = _get9(Rbw, i)
            Fb = _rtv(Rb, f_t)
            Nb = _rtv(Rb, n_t)
            nx, ny, nz = _dot(Nb, _vec(tcx, i)), _dot(Nb, _vec(tcy, i)), Nb[2]
            for j in range(nm):
                tau[off + j] += (Fb[0] * cd.PhiL[l, 0, j] + Fb[1] * cd.PhiL[l, 1, j] + Fb[2] * cd.PhiL[l, 2, j]
                                 + nx * cd.ThL[l, 0, j] + ny * cd.ThL[l, 1, j] + nz * cd.ThL[l, 2, j])
            f = _add(_vec(fb, i), f_t)
            n = _add(_add(_vec(nb, i), n_t), _cross(_sub(pt, p), f_t))
        zi = _vec(Z, i)
        tau[i] = _dot(zi, n) if cd.jtype[i] == 0 else _dot(zi, f)
        fc, nc, pc = f, n, p
    # ---- end effector
    R9, d, p_ee, v_ee, w_ee, nu = _ee_motion(cd, Rf, pf, wf, vf)
    # LOCAL spatial acceleration (Pinocchio's getFrameAcceleration): [Rᵀ p̈ − ω × v, Rᵀ α]
    _, a_ee = _point_motion(vf, af, wf, alf, d, zero, zero)
    a_l = _sub(_rtv(R9, a_ee), _cross(w_ee, v_ee))
    al_l = _rtv(R9, alf)
    nu_dot = np.empty(6)
    nu_dot[0], nu_dot[1], nu_dot[2] = a_l
    nu_dot[3], nu_dot[4], nu_dot[5] = al_l
    return tau, _array33(R9), p_ee, nu, nu_dot


@njit(cache=True, inline="always")
def _tip_frame(cd, l, off, nm, q, p, Rb):
    """(origin, rotation, section axes c_x, c_y) of flexible link l's tip frame, for its joint
    origin p and beam rotation Rb (world)."""
    s = _modal3(cd.PhiL, l, off, nm, q)
    th = _modal3(cd.ThL, l, off, nm, q)
    cxs, cys, _, _, _ = _section(th[2], th[1])
    return _add(p, _rv(Rb, (cd.Lt[l] + s[0], s[1], s[2]))), _rr(Rb, _zyx(th[0], th[1], th[2])), cxs, cys


@njit(cache=True, inline="always")
def _mode_motion(cd, l, j, Rb, cxs, cys, pt):
    """(ω_j, v_j): the world-origin motion of link l's tip frame (origin pt) per unit rate of its
    mode j — the motion of everything the tip carries."""
    cv = _rv(Rb, (cd.PhiL[l, 0, j], cd.PhiL[l, 1, j], cd.PhiL[l, 2, j]))
    cw = _rv(Rb, (cxs[0] * cd.ThL[l, 0, j] + cys[0] * cd.ThL[l, 1, j],
                  cxs[1] * cd.ThL[l, 0, j] + cys[1] * cd.ThL[l, 1, j],
                  cxs[2] * cd.ThL[l, 0, j] + cd.ThL[l, 2, j]))
    return cw, _add(cv, _cross(pt, cw))


# ============================================================================ mass matrix
# Composite-rigid-body form.  Slot s is the s-th coordinate met along the chain (θ_1, θ_2, the
# modes of a link on joint 2, θ_3, …), coordinate act[s].  Referred to the world origin, a slot's
# unit motion is a constant spatial vector S = (ω, v_O) for every body it carries rigidly: a
# revolute joint (z, p × z), a prismatic one (0, z), a mode of a flexible link the motion of
# the link's tip frame (ω_j, v_j + p_t × ω_j).  A body enters through its mass m, first moment
# c = m r and second moment I about the world origin, which add: for slots a ≤ b (chain order),
#     M[a, b] = S_a · G_b,   G_b = (I ω_b + c × v_b,  m v_b + ω_b × c)
# with (m, c, I) the sum over the bodies slot b carries rigidly.  The Gauss stations of a link move
# rigidly with every slot up to the link's joint but not with its own modes: they are part of the
# composite of those slots, and their coupling with the own modes is added separately,
#     M[a, mode j] += v_a · P_j + ω_a · Q_j,  P_j = Σ m_k φ_kj,  Q_j = Σ (m_k x_k × φ_kj + J_k h_kj e_k),
#     M[mode j, mode j'] += Σ (m_k φ_kj · φ_kj' + J_k h_kj h_kj'),
# x_k the station's world position, φ_kj = R_b Φ_k[:, j], e_k its section normal, h_kj = ∂(e·ω)/∂q̇_j.
@njit(cache=True, inline="always")
def _add_body(mc, I, m, c_local, Ic_local, R, p):
    """Add a rigid body (mass m, centre c_local and inertia Ic_local about it, in the frame (R, p))
    to the moments (mc = [m, c], I) about the world origin."""
    if m == 0.0 and Ic_local[0, 0] == 0.0 and Ic_local[1, 1] == 0.0 and Ic_local[2, 2] == 0.0:
        return
    r = _add(p, _rv(R, c_local))
    rr = _dot(r, r)
    for i in range(3):
        for j in range(3):
            s = 0.0
            for k in range(3):
                for l in range(3):
                    s += R[3 * i + k] * Ic_local[k, l] * R[3 * j + l]
            I[i, j] += s + m * ((rr if i == j else 0.0) - r[i] * r[j])
    mc[0] += m
    for i in range(3):
        mc[1 + i] += m * r[i]


@njit(cache=True, inline="always")
def _apply(G, S, slot, mc, I):
    """G[:, slot] = (I ω + c × v, m v + ω × c) for S[:, slot] = (ω, v)."""
    w = (S[0, slot], S[1, slot], S[2, slot])
    v = (S[3, slot], S[4, slot], S[5, slot])
    c = (mc[1], mc[2], mc[3])
    a = _add(_mv(I, w), _cross(c, v))
    b = _add(_scale(mc[0], v), _cross(w, c))
    G[0, slot], G[1, slot], G[2, slot] = a
    G[3, slot], G[4, slot], G[5, slot] = b


@njit(cache=True)
def mass_matrix(cd, q):
    """M(q) = Σ_b J_bᵀ I_b J_b over the rigid bodies, the Gauss-station bodies and tip bodies
    (composite-rigid-body form, see the comment above)."""
    nj = cd.jtype.shape[0]
    nq = cd.nq
    NM = cd.Phi.shape[3]
    S = np.zeros((6, nq))            # slot motions (ω, v_O), world origin
    G = np.zeros((6, nq))
    act = np.empty(nq, dtype=np.int64)   # slot → coordinate
    slot_of_joint = np.empty(nj, dtype=np.int64)
    grp = np.zeros((nj, 4))          # moments of joint i's rigid body and its stations
    grpI = np.zeros((nj, 3, 3))
    tip = np.zeros((nj, 4))          # moments of a body on the tip frame
    tipI = np.zeros((nj, 3, 3))
    P = np.zeros((nj, NM, 3))
    Q = np.zeros((nj, NM, 3))
    Mee = np.zeros((nj, NM, NM))
    phi = np.empty((NM, 3))
    h = np.empty(NM)
    na = 0
    Rpar = _I9
    po = (0.0, 0.0, 0.0)
    # ---- forward: frames, slot motions, body moments
    for i in range(nj):
        R, z, d = _joint_frame(cd, i, q[i], Rpar)
        p = _add(po, d)
        slot_of_joint[i] = na
        act[na] = i
        if cd.jtype[i] == 0:
            S[0, na], S[1, na], S[2, na] = z
            pz = _cross(p, z)
            S[3, na], S[4, na], S[5, na] = pz
        else:
            S[3, na], S[4, na], S[5, na] = z
        na += 1
        _add_body(grp[i], grpI[i], cd.bm[i], cd.bc[i], cd.bI[i], R, p)
        l = cd.flex[i]
        if l < 0:
            Rpar = R
            po = p
            continue
        off, nm = cd.off[l], cd.nmod[l]
        s0 = na
        Rb = _rr(R, _r9(cd.B, l))
        Phi, Th = cd.Phi[l], cd.Th[l]
        for k in range(cd.nst[l]):
            mk, Jk = cd.ms[l, k], cd.Js[l, k]
            s = _modal3(Phi, k, off, nm, q)
            x = _add(p, _rv(Rb, (cd.xs[l, k] + s[0], s[1], s[2])))     # world position
            ty = _modal(Th, k, 1, off, nm, q)
            tz = _modal(Th, k, 2, off, nm, q)
            cxs, _, _, _, _ = _section(tz, ty)
            e = _rv(Rb, cxs)
            sy = -cxs[2]
            xx = _dot(x, x)
            grp[i, 0] += mk
            for r in range(3):
                grp[i, 1 + r] += mk * x[r]
                for c in range(3):
                    grpI[i, r, c] += mk * ((xx if r == c else 0.0) - x[r] * x[c]) + Jk * e[r] * e[c]
            for j in range(nm):
                f = _rv(Rb, (Phi[k, 0, j], Phi[k, 1, j], Phi[k, 2, j]))
                phi[j, 0], phi[j, 1], phi[j, 2] = f
                h[j] = Th[k, 0, j] - sy * Th[k, 2, j]
                xf = _cross(x, f)
                for r in range(3):
                    P[i, j, r] += mk * f[r]
                    Q[i, j, r] += mk * xf[r] + Jk * h[j] * e[r]
            for j in range(nm):
                for jj in range(j, nm):
                    Mee[i, j, jj] += (mk * (phi[j, 0] * phi[jj, 0] + phi[j, 1] * phi[jj, 1] + phi[j, 2] * phi[jj, 2])
                                      + Jk * h[j] * h[jj])
        # tip frame and the slot motions of the modes (the tip's rigid motion per unit q̇_j)
        pt, Ro, cxs, cys = _tip_frame(cd, l, off, nm, q, p, Rb)
        for j in range(nm):
            cw, vO = _mode_motion(cd, l, j, Rb, cxs, cys, pt)
            act[na] = off + j
            S[0, na], S[1, na], S[2, na] = cw
            S[3, na], S[4, na], S[5, na] = vO
            na += 1
        _add_body(tip[i], tipI[i], cd.tm[l], cd.tc[l], cd.tI[l], Ro, pt)
        Rpar = Ro
        po = pt
    # ---- backward: composite moments, G = composite · S per slot
    mc = np.zeros(4)
    Ic = np.zeros((3, 3))
    for i in range(nj - 1, -1, -1):
        l = cd.flex[i]
        if l >= 0:
            mc += tip[i]
            Ic += tipI[i]
            s0 = slot_of_joint[i] + 1
            for j in range(cd.nmod[l]):
                _apply(G, S, s0 + j, mc, Ic)
        mc += grp[i]
        Ic += grpI[i]
        _apply(G, S, slot_of_joint[i], mc, Ic)
    # ---- M by slots (upper triangle), the stations' own-mode terms, scatter to coordinates
    Mc = np.zeros((nq, nq))
    for ia in range(nq):
        for ib in range(ia, nq):
            Mc[ia, ib] = (S[0, ia] * G[0, ib] + S[1, ia] * G[1, ib] + S[2, ia] * G[2, ib]
                          + S[3, ia] * G[3, ib] + S[4, ia] * G[4, ib] + S[5, ia] * G[5, ib])
    for i in range(nj):
        l = cd.flex[i]
        if l < 0:
            continue
        s0 = slot_of_joint[i] + 1
        nm = cd.nmod[l]
        for ia in range(s0):
            for j in range(nm):
                Mc[ia, s0 + j] += (S[3, ia] * P[i, j, 0] + S[4, ia] * P[i, j, 1] + S[5, ia] * P[i, j, 2]
                                   + S[0, ia] * Q[i, j, 0] + S[1, ia] * Q[i, j, 1] + S[2, ia] * Q[i, j, 2])
        for j in range(nm):
            for jj in range(j, nm):
                Mc[s0 + j, s0 + jj] += Mee[i, j, jj]
    M = np.empty((nq, nq))
    for ia in range(nq):
        a_ = act[ia]
        M[a_, a_] = Mc[ia, ia]
        for ib in range(ia + 1, nq):
            b_ = act[ib]
            M[a_, b_] = Mc[ia, ib]
            M[b_, a_] = Mc[ia, ib]
    return M


# ============================================================================ rigid chains
@njit(cache=True)
def rigid_placement_and_jacobian(cd, q):
    """(p, R, Ĵ) of the end effector of a *rigid* chain (no flexible links): world placement and
    LOCAL Jacobian, Ĵ[:, j] = [Rᵀ (z_j × (p − p_j)); Rᵀ z_j] for a revolute joint, [Rᵀ z_j; 0] for a
    prismatic one (as Pinocchio's ``getFrameJacobian(..., LOCAL)``)."""
    nj = cd.jtype.shape[0]
    P = np.empty((nj, 3))
    Z = np.empty((nj, 3))
    Rpar = _I9
    po = (0.0, 0.0, 0.0)
    ie = cd.ee[0]
    for i in range(ie + 1):
        Rpar, z, d = _joint_frame(cd, i, q[i], Rpar)
        po = _add(po, d)
        _set(P, i, po)
        _set(Z, i, z)
    R = _rr(Rpar, _m9(cd.eeR))
    pe = _add(po, _rv(Rpar, (cd.eep[0], cd.eep[1], cd.eep[2])))
    p = np.empty(3)
    p[0], p[1], p[2] = pe
    J = np.zeros((6, cd.nq))
    for j in range(ie + 1):
        z = _vec(Z, j)
        if cd.jtype[j] == 0:
            lin = _rtv(R, _cross(z, _sub(pe, _vec(P, j))))
            ang = _rtv(R, z)
            J[3, j], J[4, j], J[5, j] = ang
        else:
            lin = _rtv(R, z)
        J[0, j], J[1, j], J[2, j] = lin
    return p, _array33(R), J


@njit(cache=True)
def rigid_ee_motion(cd, q, v, a):
    """(R, p, ν, ν̇) of the end effector of a *rigid* chain (no flexible links): world placement,
    LOCAL twist and LOCAL spatial acceleration (as Pinocchio's ``getFrameVelocity`` /
    ``getFrameAcceleration(..., LOCAL)``) — the kinematics of :func:`inverse_dynamics` without its
    dynamics."""
    zero = (0.0, 0.0, 0.0)
    po, wo, vo, alo, aco = zero, zero, zero, zero, zero
    Rpar = _I9
    ie = cd.ee[0]
    for i in range(ie + 1):
        Rpar, z, d = _joint_frame(cd, i, q[i], Rpar)
        vel, acc, w, al = _joint_motion(cd.jtype[i], z, d, v[i], a[i], vo, aco, wo, alo)
        po, wo, vo, alo, aco = _add(po, d), w, vel, al, acc
    R9 = _rr(Rpar, _m9(cd.eeR))
    d = _rv(Rpar, (cd.eep[0], cd.eep[1], cd.eep[2]))
    p = np.empty(3)
    p[0], p[1], p[2] = po[0] + d[0], po[1] + d[1], po[2] + d[2]
    v_ee, a_ee = _point_motion(vo, aco, wo, alo, d, zero, zero)
    vl = _rtv(R9, v_ee)
    wl = _rtv(R9, wo)
    al_ = _sub(_rtv(R9, a_ee), _cross(wl, vl))
    aw = _rtv(R9, alo)
    R = _array33(R9)
    nu = np.empty(6)
    nu_dot = np.empty(6)
    for c in range(3):
        nu[c], nu[3 + c] = vl[c], wl[c]
        nu_dot[c], nu_dot[3 + c] = al_[c], aw[c]
    return R, p, nu, nu_dot


@njit(cache=True)
def tip_jacobian(cd, q):
    """(R, p, J) of the end effector of the chain (flexible links included): world placement and
    LOCAL Jacobian in the chain's coordinates (as Pinocchio's ``getFrameJacobian(..., LOCAL)`` of
    the fine model, times T).  J[:, c] = [Rᵀ (v_c + ω_c × p); Rᵀ ω_c] for the world-origin motion
    (ω_c, v_c) of coordinate c: a joint's axis, or a mode of a link inboard of the end effector
    (the rigid motion of its tip frame, which carries everything outboard)."""
    S = np.zeros((6, cd.nq))          # world-origin motion per coordinate (ω, v)
    zero = (0.0, 0.0, 0.0)
    Rpar, po = _I9, zero
    ie = cd.ee[0]
    ee_outboard = cd.ee[1] == 1 or cd.flex[ie] < 0
    Rf, pf = _I9, zero
    for i in range(ie + 1):
        R, z, d = _joint_frame(cd, i, q[i], Rpar)
        p = _add(po, d)
        if cd.jtype[i] == 0:
            S[0, i], S[1, i], S[2, i] = z
            S[3, i], S[4, i], S[5, i] = _cross(p, z)
        else:
            S[3, i], S[4, i], S[5, i] = z
        l = cd.flex[i]
        if l < 0 or (i == ie and not ee_outboard):
            Ro, pt = R, p
        else:
            off, nm = cd.off[l], cd.nmod[l]
            Rb = _rr(R, _r9(cd.B, l))
            pt, Ro, cxs, cys = _tip_frame(cd, l, off, nm, q, p, Rb)
            for j in range(nm):
                cw, vO = _mode_motion(cd, l, j, Rb, cxs, cys, pt)
                S[0, off + j], S[1, off + j], S[2, off + j] = cw
                S[3, off + j], S[4, off + j], S[5, off + j] = vO
        if i == ie:
            Rf, pf = (Ro, pt) if ee_outboard else (R, p)
        Rpar, po = Ro, pt
    R9 = _rr(Rf, _m9(cd.eeR))
    pe = _add(pf, _rv(Rf, (cd.eep[0], cd.eep[1], cd.eep[2])))
    J = np.zeros((6, cd.nq))
    for c in range(cd.nq):
        w = (S[0, c], S[1, c], S[2, c])
        lin = _rtv(R9, _add((S[3, c], S[4, c], S[5, c]), _cross(w, pe)))
        ang = _rtv(R9, w)
        J[0, c], J[1, c], J[2, c] = lin
        J[3, c], J[4, c], J[5, c] = ang
    p_ee = np.empty(3)
    p_ee[0], p_ee[1], p_ee[2] = pe
    return _array33(R9), p_ee, J


@njit(cache=True)
def tip_motion(cd, q, v):
    """(R, p, ν) of the end effector: world placement and LOCAL twist [v, ω] — the forward
    kinematics of :func:`inverse_dynamics` alone (joint and tip frames up to the end effector;
    no stations, no wrenches), for the tip state."""
    zero = (0.0, 0.0, 0.0)
    po, wo, vo = zero, zero, zero
    Rpar = _I9
    ie = cd.ee[0]
    ee_outboard = cd.ee[1] == 1 or cd.flex[ie] < 0
    Rf, pf, wf, vf = _I9, zero, zero, zero
    for i in range(ie + 1):
        R, z, d = _joint_frame(cd, i, q[i], Rpar)
        vel = _add(vo, _cross(wo, d))
        if cd.jtype[i] == 0:
            w = _add(wo, _scale(v[i], z))
        else:
            vel = _add(vel, _scale(v[i], z))
            w = wo
        p = _add(po, d)
        l = cd.flex[i]
        if l < 0 or (i == ie and not ee_outboard):
            Ro, pt, wt, vt = R, p, w, vel
        else:
            off, nm = cd.off[l], cd.nmod[l]
            Rb = _rr(R, _r9(cd.B, l))
            s = _modal3(cd.PhiL, l, off, nm, q)
            dt_ = _rv(Rb, (cd.Lt[l] + s[0], s[1], s[2]))
            pt = _add(p, dt_)
            vt = _add(_add(vel, _cross(w, dt_)), _rv(Rb, _modal3(cd.PhiL, l, off, nm, v)))
            th = _modal3(cd.ThL, l, off, nm, q)
            dth = _modal3(cd.ThL, l, off, nm, v)
            cxs, cys, _, _, _ = _section(th[2], th[1])
            wrel = (cxs[0] * dth[0] + cys[0] * dth[1], cxs[1] * dth[0] + cys[1] * dth[1], cxs[2] * dth[0] + dth[2])
            wt = _add(w, _rv(Rb, wrel))
            Ro = _rr(Rb, _zyx(th[0], th[1], th[2]))
        if i == ie:
            if ee_outboard:
                Rf, pf, wf, vf = Ro, pt, wt, vt
            else:
                Rf, pf, wf, vf = R, p, w, vel
        Rpar, po, wo, vo = Ro, pt, wt, vt
    R9, d, p_ee, v_ee, w_ee, nu = _ee_motion(cd, Rf, pf, wf, vf)
    return _array33(R9), p_ee, nu
