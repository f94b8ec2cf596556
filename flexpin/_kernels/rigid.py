"""Compiled kinematics of a *rigid* serial chain: the end effector's placement, LOCAL Jacobian,
twist and spatial acceleration.

The μ-tip laws need the rigid forward kinematics F(θ) and Jacobian Ĵ_θ(θ, 0) of the arm (eqs. 28–30)
and the desired motion of the cycloidal manoeuvre; the arm's chain without its modes gives both
(:func:`flexpin.model.packing.rigid_view`).  Same joint-frame recursion as
:mod:`flexpin._kernels.chain`, whose per-joint helpers these functions share; the tests compare
them with Pinocchio's ``getFrameJacobian`` / ``getFrameVelocity`` / ``getFrameAcceleration``
(LOCAL).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .calls import kept_until_here, unowned
from .chain import _joint_frame, _joint_motion
from .frames import _I9, _add, _array33, _cross, _m9, _point_motion, _rr, _rtv, _rv, _set, _sub, _vec


@njit(cache=True)
def rigid_placement_and_jacobian(cd, q):
    """(p, R, Ĵ) of the end effector of a *rigid* chain (no flexible links): world placement and
    LOCAL Jacobian, Ĵ[:, j] = [Rᵀ (z_j × (p − p_j)); Rᵀ z_j] for a revolute joint, [Rᵀ z_j; 0] for a
    prismatic one (as Pinocchio's ``getFrameJacobian(..., LOCAL)``)."""
    # the arguments and the scratch arrays seen as borrowed (:func:`flexpin._kernels.calls.unowned`):
    # no atomic reference counts where the helpers take them
    cd, q = unowned((cd, q))
    nj = cd.jtype.shape[0]
    own = (np.empty((nj, 3)), np.empty((nj, 3)))
    P, Z = unowned(own)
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
    kept_until_here(own)
    return p, _array33(R), J


@njit(cache=True)
def rigid_ee_motion(cd, q, v, a):
    """(R, p, ν, ν̇) of the end effector of a *rigid* chain (no flexible links): world placement,
    LOCAL twist and LOCAL spatial acceleration (as Pinocchio's ``getFrameVelocity`` /
    ``getFrameAcceleration(..., LOCAL)``) — the kinematics of :func:`inverse_dynamics` without its
    dynamics."""
    cd, q, v, a = unowned((cd, q, v, a))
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
