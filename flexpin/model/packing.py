"""Pack a model for the compiled kernels: a :class:`~flexpin.model.arm.FlexibleArm` or a rigid
Pinocchio chain into the arrays of :class:`flexpin._kernels.layouts.ChainData`.

The kernels (:mod:`flexpin._kernels.chain`) compute the same Lagrangian dynamics as the fine
Pinocchio model of a flexible arm (same Gauss stations and weights, same section kinematics, same
tip attachment); this module reads those stations, shapes and inertias off the arm.  Supported:
serial chains of 1-dof revolute/prismatic joints (any axis); anything else packs to None and the
arm keeps its Pinocchio path.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .._kernels.layouts import ChainData, RigidChain
from .stiffening import stiffening_of


def rigid_view(cd: ChainData) -> RigidChain:
    """The :class:`RigidChain` of a chain without flexible links (the same arrays, not copies)."""
    if cd.flex.size and int(cd.flex.max()) >= 0:
        raise ValueError("rigid_view: the chain has flexible links")
    return RigidChain(cd.jtype, cd.axis, cd.relR, cd.relp, cd.ee, cd.eeR, cd.eep, cd.nq)


_REVOLUTE = {
    "JointModelRX": (0, (1.0, 0.0, 0.0)),
    "JointModelRY": (0, (0.0, 1.0, 0.0)),
    "JointModelRZ": (0, (0.0, 0.0, 1.0)),
    "JointModelPX": (1, (1.0, 0.0, 0.0)),
    "JointModelPY": (1, (0.0, 1.0, 0.0)),
    "JointModelPZ": (1, (0.0, 0.0, 1.0)),
}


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
    """Pack a :class:`~flexpin.model.arm.FlexibleArm` for the kernels; None when its structure is not
    a serial chain of 1-dof revolute/prismatic joints (the Pinocchio path is used then)."""
    return _pack(arm.urdf_model, arm.model, arm.links, arm.ee_id, int(arm.nq), np.asarray(arm.gravity, dtype=float))


def rigid_chain_data(model: pin.Model, ee_frame_id: int) -> ChainData | None:
    """Pack a rigid Pinocchio model (e.g. :class:`~flexpin.model.kinematics.RigidKinematics`' model)
    with its end-effector frame; None when it is not a serial chain of 1-dof joints.  Packed without
    gravity (the controllers read its kinematics only)."""
    return _pack(model, model, [], ee_frame_id, int(model.nv), np.zeros(3))


def _stiffening_arrays(links):
    """(gon, gnb, gna, gG, gk, ngeo) of :class:`ChainData` for the links' geometric stiffening."""
    nl = max(len(links), 1)
    sts = [stiffening_of(lk.beam) if lk.beam.geometric_stiffening else None for lk in links]
    NA = max([st.k.size for st in sts if st is not None], default=1)
    NB = max([st.n_bending for st in sts if st is not None], default=1)
    gon = np.zeros(nl, dtype=np.int64)
    gnb = np.zeros(nl, dtype=np.int64)
    gna = np.zeros(nl, dtype=np.int64)
    gG = np.zeros((nl, NA, NB, NB))
    gk = np.ones((nl, NA))
    for l, st in enumerate(sts):
        if st is None:
            continue
        gon[l], gnb[l], gna[l] = 1, st.n_bending, st.k.size
        gG[l, : st.k.size, : st.n_bending, : st.n_bending] = st.G
        gk[l, : st.k.size] = st.k
    return gon, gnb, gna, gG, gk, int(gon.sum())


def _pack(rm: pin.Model, fm: pin.Model, links, ee_id: int, nq: int, gravity: np.ndarray) -> ChainData | None:
    """rm: the rigid (URDF) model whose joints are the chain; fm: the model the joint placements,
    inertias and frames are read from (the fine model of a flexible arm, or rm itself); gravity (3,)
    in the world frame."""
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
        jp = fm.jointPlacements[fine_id[j]]  # in the parent's outboard frame (tip frame if flexible)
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
                body = fm.inertias[first + 3]  # the station body sits on the RX joint
                xs[l, k], ms[l, k], Js[l, k] = x, body.mass, body.inertia[0, 0]
                if np.linalg.norm(body.lever) > 0 or abs(body.inertia[1, 1]) + abs(body.inertia[2, 2]) > 0:
                    return None
            P, T = lk.beam.shapes(lk.stations)
            Phi[l, : len(lk.stations), :, : lk.beam.n_modes] = P
            Th[l, : len(lk.stations), :, : lk.beam.n_modes] = T
            Lt[l] = lk.beam.length
            P, T = lk.beam.shapes([lk.beam.length])
            PhiL[l, :, : lk.beam.n_modes] = P[0]
            ThL[l, :, : lk.beam.n_modes] = T[0]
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
    return ChainData(
        jtype,
        axis,
        relR,
        relp,
        bm,
        bc,
        bI,
        flex,
        B,
        off,
        nmod,
        nst,
        xs,
        ms,
        Js,
        Phi,
        Th,
        Lt,
        PhiL,
        ThL,
        tm,
        tc,
        tI,
        ee,
        np.ascontiguousarray(ef.placement.rotation),
        np.ascontiguousarray(ef.placement.translation),
        nq,
        np.array(gravity, dtype=float),
        *_stiffening_arrays(links),
        *_modal_integrals(xs, ms, Phi),
    )


def _modal_integrals(xs: np.ndarray, ms: np.ndarray, Phi: np.ndarray) -> tuple:
    """(mPhi, mPhiPhi, mxPhi, mPhixPhi) of :class:`ChainData`: the sums over a link's stations that
    do not depend on the configuration (the beam frame rotates, but R_b is orthogonal)."""
    mPhi = np.ascontiguousarray(np.einsum("ls,lsrj->lrj", ms, Phi))
    mPhiPhi = np.ascontiguousarray(np.einsum("ls,lsri,lsrj->lij", ms, Phi, Phi))
    ex = np.zeros(Phi.shape[:2] + (3,))
    ex[..., 0] = xs
    # (x_k e_x) × Φ_k[:, j] and Φ_k[:, a] × Φ_k[:, j], weighted by m_k
    mxPhi = np.ascontiguousarray(np.einsum("ls,lsjr->ljr", ms, np.cross(ex[:, :, None, :], Phi.transpose(0, 1, 3, 2))))
    cr = np.cross(Phi.transpose(0, 1, 3, 2)[:, :, :, None, :], Phi.transpose(0, 1, 3, 2)[:, :, None, :, :])
    mPhixPhi = np.ascontiguousarray(np.einsum("ls,lsajr->lajr", ms, cr))
    return mPhi, mPhiPhi, mxPhi, mPhixPhi
