"""Compiled dynamics of a serial chain with assumed-modes links (the truth model's fast path).

:class:`flexpin.model.arm.FlexibleArm` builds its dynamics from a fine Pinocchio model — each beam a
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

import numpy as np
from numba import njit

from .calls import kept_until_here, unowned

from .frames import (
    _I9,
    _add,
    _array33,
    _axis_rotation,
    _cross,
    _dot,
    _get9,
    _modal,
    _modal3,
    _mv,
    _point_motion,
    _put9,
    _r9,
    _rigid_wrench,
    _rr,
    _rtv,
    _rv,
    _scale,
    _section,
    _section_motion,
    _set,
    _sub,
    _vec,
    _zyx,
    _m9,
)


@njit(cache=True, inline="always")
def _joint_frame(cd, i, qi, Rpar):
    """Frame of joint i hanging from its parent's outboard frame (rotation Rpar): (R, z, d), its
    rotation, the joint axis and the joint origin's offset from the parent's origin (world)."""
    Rt = _rr(Rpar, _r9(cd.relR, i))
    ax = _vec(cd.axis, i)
    z = _rv(Rt, ax)
    d = _rv(Rpar, _vec(cd.relp, i))
    if cd.jtype[i] == 0:  # revolute
        return _rr(Rt, _axis_rotation(ax, qi)), z, d
    return Rt, z, _add(d, _scale(qi, z))  # prismatic: the origin slides along z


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
    """Inertial generalised force M(q) a + h(q, v) (with gravity ``cd.grav``; no K or D) and the end
    effector.  Gravity enters as an acceleration −g of the base (every body's inertial force is then
    m (a − g)); the end effector's acceleration is reported without it.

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
    # the arguments seen as borrowed (the caller keeps them alive; none is returned): no atomic
    # reference counts where the per-station helpers below take them
    cd, q, v, a = unowned((cd, q, v, a))
    nj = cd.jtype.shape[0]
    tau = np.zeros(cd.nq)
    # the scratch arrays: views of one zeroed buffer, seen as borrowed (no atomic reference
    # counts where the helpers below take them; the buffer is kept alive by kept_until_here)
    own = np.zeros(36 * nj)
    buf = unowned(own)
    P = buf[: 3 * nj].reshape((nj, 3))  # joint origin
    Z = buf[3 * nj : 6 * nj].reshape((nj, 3))  # joint axis
    Po = buf[6 * nj : 9 * nj].reshape((nj, 3))  # outboard origin (tip point of a flexible link)
    fb = buf[9 * nj : 12 * nj].reshape((nj, 3))  # wrench of the link's own bodies about its joint origin
    nb = buf[12 * nj : 15 * nj].reshape((nj, 3))
    ft = buf[15 * nj : 18 * nj].reshape((nj, 3))  # wrench of a body on the tip frame, about the tip point
    nt = buf[18 * nj : 21 * nj].reshape((nj, 3))
    tcx = buf[21 * nj : 24 * nj].reshape((nj, 3))  # tip section axes c_x, c_y (beam frame)
    tcy = buf[24 * nj : 27 * nj].reshape((nj, 3))
    Rbw = buf[27 * nj : 36 * nj].reshape((nj, 9))  # beam frame rotation of a flexible link
    zero = (0.0, 0.0, 0.0)
    g = (cd.grav[0], cd.grav[1], cd.grav[2])
    po, wo, vo, alo = zero, zero, zero, zero
    aco = (0.0 - g[0], 0.0 - g[1], 0.0 - g[2])  # base acceleration −g (exactly zero without gravity)
    Rpar = _I9
    ie = cd.ee[0]
    ee_outboard = cd.ee[1] == 1 or cd.flex[ie] < 0
    Rf, pf, wf, vf, af, alf = _I9, zero, zero, zero, zero, zero  # the frame carrying the ee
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
                _, ak = _point_motion(
                    vel, acc, w, al, dk, _rv(Rb, _modal3(Phi, k, off, nm, v)), _rv(Rb, _modal3(Phi, k, off, nm, a))
                )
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
                    tau[off + j] += (
                        Fb[0] * Phi[k, 0, j]
                        + Fb[1] * Phi[k, 1, j]
                        + Fb[2] * Phi[k, 2, j]
                        + nx * Th[k, 0, j]
                        + ny * Th[k, 1, j]
                        + nz * Th[k, 2, j]
                    )
            # ---- tip frame
            s = _modal3(cd.PhiL, l, off, nm, q)
            dt_ = _rv(Rb, (cd.Lt[l] + s[0], s[1], s[2]))
            pt = _add(p, dt_)
            vt, act = _point_motion(
                vel, acc, w, al, dt_, _rv(Rb, _modal3(cd.PhiL, l, off, nm, v)), _rv(Rb, _modal3(cd.PhiL, l, off, nm, a))
            )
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
                tau[off + j] += (
                    Fb[0] * cd.PhiL[l, 0, j]
                    + Fb[1] * cd.PhiL[l, 1, j]
                    + Fb[2] * cd.PhiL[l, 2, j]
                    + nx * cd.ThL[l, 0, j]
                    + ny * cd.ThL[l, 1, j]
                    + nz * cd.ThL[l, 2, j]
                )
            f = _add(_vec(fb, i), f_t)
            n = _add(_add(_vec(nb, i), n_t), _cross(_sub(pt, p), f_t))
        zi = _vec(Z, i)
        tau[i] = _dot(zi, n) if cd.jtype[i] == 0 else _dot(zi, f)
        fc, nc, pc = f, n, p
    # ---- end effector
    R9, d, p_ee, v_ee, w_ee, nu = _ee_motion(cd, Rf, pf, wf, vf)
    # LOCAL spatial acceleration (Pinocchio's getFrameAcceleration): [Rᵀ p̈ − ω × v, Rᵀ α]
    _, a_ee = _point_motion(vf, af, wf, alf, d, zero, zero)
    a_ee = _add(a_ee, g)  # (the forward pass carried the base acceleration −g)
    a_l = _sub(_rtv(R9, a_ee), _cross(w_ee, v_ee))
    al_l = _rtv(R9, alf)
    nu_dot = np.empty(6)
    nu_dot[0], nu_dot[1], nu_dot[2] = a_l
    nu_dot[3], nu_dot[4], nu_dot[5] = al_l
    kept_until_here(own)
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
    cw = _rv(
        Rb,
        (
            cxs[0] * cd.ThL[l, 0, j] + cys[0] * cd.ThL[l, 1, j],
            cxs[1] * cd.ThL[l, 0, j] + cys[1] * cd.ThL[l, 1, j],
            cxs[2] * cd.ThL[l, 0, j] + cd.ThL[l, 2, j],
        ),
    )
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
    cd, q = unowned((cd, q))  # (borrowed from the caller: see inverse_dynamics)
    nj = cd.jtype.shape[0]
    nq = cd.nq
    NM = cd.Phi.shape[3]
    # the scratch arrays: views of two zeroed buffers, seen as borrowed (no atomic reference
    # counts where the helpers below take them or views of them; kept alive by kept_until_here)
    own = (
        np.zeros(12 * nq + 26 * nj + 6 * nj * NM + nj * NM * NM + NM + 13 + nq * nq),
        np.zeros(nq + nj, np.int64),
    )
    buf, ibuf = unowned(own)
    o = 0
    S = buf[o : o + 6 * nq].reshape((6, nq))  # slot motions (ω, v_O), world origin
    o += 6 * nq
    G = buf[o : o + 6 * nq].reshape((6, nq))
    o += 6 * nq
    grp = buf[o : o + 4 * nj].reshape((nj, 4))  # moments of joint i's rigid body and its stations
    o += 4 * nj
    grpI = buf[o : o + 9 * nj].reshape((nj, 3, 3))
    o += 9 * nj
    tip = buf[o : o + 4 * nj].reshape((nj, 4))  # moments of a body on the tip frame
    o += 4 * nj
    tipI = buf[o : o + 9 * nj].reshape((nj, 3, 3))
    o += 9 * nj
    P = buf[o : o + 3 * nj * NM].reshape((nj, NM, 3))
    o += 3 * nj * NM
    Q = buf[o : o + 3 * nj * NM].reshape((nj, NM, 3))
    o += 3 * nj * NM
    Mee = buf[o : o + nj * NM * NM].reshape((nj, NM, NM))
    o += nj * NM * NM
    h = buf[o : o + NM]
    o += NM
    mc = buf[o : o + 4]  # mc, Ic: the composite moments of the backward pass
    o += 4
    Ic = buf[o : o + 9].reshape((3, 3))
    o += 9
    Mc = buf[o : o + nq * nq].reshape((nq, nq))  # M by slots
    act = ibuf[:nq]  # slot → coordinate
    slot_of_joint = ibuf[nq:]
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
            x = _add(p, _rv(Rb, (cd.xs[l, k] + s[0], s[1], s[2])))  # world position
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
            # the section-normal terms (the translational ones are the link's modal integrals, below)
            for j in range(nm):
                h[j] = Th[k, 0, j] - sy * Th[k, 2, j]
                for r in range(3):
                    Q[i, j, r] += Jk * h[j] * e[r]
            for j in range(nm):
                for jj in range(j, nm):
                    Mee[i, j, jj] += Jk * h[j] * h[jj]
        # Σ_k m_k φ_kj = R_b Σ_k m_k Φ_kj,  Σ_k m_k φ_kj · φ_kj' = Σ_k m_k Φ_kj · Φ_kj',
        # Σ_k m_k x_k × φ_kj = p × P_j + R_b Σ_k m_k (x_k e_x + Φ_k q_e) × Φ_kj  (x_k = p + R_b(x_k e_x + Φ_k q_e))
        for j in range(nm):
            Pj = _rv(Rb, (cd.mPhi[l, 0, j], cd.mPhi[l, 1, j], cd.mPhi[l, 2, j]))
            u0, u1, u2 = cd.mxPhi[l, j, 0], cd.mxPhi[l, j, 1], cd.mxPhi[l, j, 2]
            for a_ in range(nm):
                qa = q[off + a_]
                u0 += qa * cd.mPhixPhi[l, a_, j, 0]
                u1 += qa * cd.mPhixPhi[l, a_, j, 1]
                u2 += qa * cd.mPhixPhi[l, a_, j, 2]
            xq = _add(_cross(p, Pj), _rv(Rb, (u0, u1, u2)))
            for r in range(3):
                P[i, j, r] = Pj[r]
                Q[i, j, r] += xq[r]
            for jj in range(j, nm):
                Mee[i, j, jj] += cd.mPhiPhi[l, j, jj]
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
    for ia in range(nq):
        for ib in range(ia, nq):
            Mc[ia, ib] = (
                S[0, ia] * G[0, ib]
                + S[1, ia] * G[1, ib]
                + S[2, ia] * G[2, ib]
                + S[3, ia] * G[3, ib]
                + S[4, ia] * G[4, ib]
                + S[5, ia] * G[5, ib]
            )
    for i in range(nj):
        l = cd.flex[i]
        if l < 0:
            continue
        s0 = slot_of_joint[i] + 1
        nm = cd.nmod[l]
        for ia in range(s0):
            for j in range(nm):
                Mc[ia, s0 + j] += (
                    S[3, ia] * P[i, j, 0]
                    + S[4, ia] * P[i, j, 1]
                    + S[5, ia] * P[i, j, 2]
                    + S[0, ia] * Q[i, j, 0]
                    + S[1, ia] * Q[i, j, 1]
                    + S[2, ia] * Q[i, j, 2]
                )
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
    kept_until_here(own)
    return M


@njit(cache=True)
def tip_jacobian(cd, q):
    """(R, p, J) of the end effector of the chain (flexible links included): world placement and
    LOCAL Jacobian in the chain's coordinates (as Pinocchio's ``getFrameJacobian(..., LOCAL)`` of
    the fine model, times T).  J[:, c] = [Rᵀ (v_c + ω_c × p); Rᵀ ω_c] for the world-origin motion
    (ω_c, v_c) of coordinate c: a joint's axis, or a mode of a link inboard of the end effector
    (the rigid motion of its tip frame, which carries everything outboard)."""
    S = np.zeros((6, cd.nq))  # world-origin motion per coordinate (ω, v)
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
