"""The array layouts the kernels read: a packed chain, its rigid view and a packed law.

The kernels take plain NamedTuples of arrays (numba reads their fields by name).  This module
fixes the fields; the layers above fill them: :mod:`flexpin.model.packing` packs a
:class:`~flexpin.model.arm.FlexibleArm` or a rigid Pinocchio model into a :class:`ChainData`, and
the built-in controllers of :mod:`flexpin.control` pack themselves into a :class:`LawData`.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

#: cos ψ2 (here: hypot(R00, R10)) below which the 3-2-1 angles are declared singular; compiled
#: into the kernels as a constant, and used by :mod:`flexpin.model.kinematics` for the same test
EULER_SINGULAR_COS = 1e-6

#: A run has stalled when STALL_STEPS accepted steps together advance less than STALL_FRACTION of
#: its length: its step size collapsed without underflowing (e.g. near a singularity), and it would
#: crawl on without end.  Both integration paths test it (:func:`flexpin._kernels.rosenbrock.integrate`,
#: :class:`flexpin.sim.integrators.Rosenbrock`).
STALL_STEPS, STALL_FRACTION = 500, 1e-5


class ChainData(NamedTuple):
    """Arrays describing the chain (built by :func:`chain_data`; read by the kernels)."""

    jtype: np.ndarray  #: (nj,) 0 revolute, 1 prismatic
    axis: np.ndarray  #: (nj, 3) joint axis in its frame
    relR: np.ndarray  #: (nj, 3, 3) joint placement in the parent's outboard frame
    relp: np.ndarray  #: (nj, 3)
    bm: np.ndarray  #: (nj,) rigid body mass on joint i (residual for a flexible link)
    bc: np.ndarray  #: (nj, 3) its centre of mass in joint frame i
    bI: np.ndarray  #: (nj, 3, 3) its inertia about the centre of mass, joint frame i
    flex: np.ndarray  #: (nj,) index of the flexible link carried by joint i, or -1
    B: np.ndarray  #: (nl, 3, 3) beam frame rotation in the joint frame
    off: np.ndarray  #: (nl,) first elastic coordinate of the link in q
    nmod: np.ndarray  #: (nl,) number of modes
    nst: np.ndarray  #: (nl,) number of stations
    xs: np.ndarray  #: (nl, S) station positions along the beam
    ms: np.ndarray  #: (nl, S) station masses
    Js: np.ndarray  #: (nl, S) station polar inertias
    Phi: np.ndarray  #: (nl, S, 3, NM) displacement shapes at the stations (beam frame)
    Th: np.ndarray  #: (nl, S, 3, NM) section rotation shapes (about beam x, y, z)
    Lt: np.ndarray  #: (nl,) beam length (tip station)
    PhiL: np.ndarray  #: (nl, 3, NM) tip displacement shapes
    ThL: np.ndarray  #: (nl, 3, NM) tip rotation shapes
    tm: np.ndarray  #: (nl,) mass of a body attached to the tip frame (usually 0)
    tc: np.ndarray  #: (nl, 3)
    tI: np.ndarray  #: (nl, 3, 3)
    ee: np.ndarray  #: (2,) [joint index carrying the end-effector frame, 1 if on its tip]
    eeR: np.ndarray  #: (3, 3) end-effector placement in that (joint or tip) frame
    eep: np.ndarray  #: (3,)
    nq: int
    grav: np.ndarray  #: (3,) gravitational acceleration (world); zero in orbit
    gon: np.ndarray  #: (nl,) 1 if link l has geometric stiffening (flexpin.model.stiffening)
    gnb: np.ndarray  #: (nl,) its bending modes per plane nb (coordinates v: off.., w: off+nb.., a: off+2nb..)
    gna: np.ndarray  #: (nl,) its axial modes
    gG: np.ndarray  #: (nl, NA, NB, NB) G_m,ij = EA ∫ ψ_m′ ψ_i′ ψ_j′
    gk: np.ndarray  #: (nl, NA) k_m = EA ∫ ψ_m′²
    ngeo: int  #: number of links with geometric stiffening (0: the linear elastic force K q)
    #: the stations' configuration-independent modal integrals (beam frame), read by the mass
    #: matrix: Σ_k m_k Φ_k (nl, 3, NM), Σ_k m_k Φ_kᵀ Φ_k (nl, NM, NM),
    #: Σ_k m_k (x_k e_x) × Φ_k[:, j] (nl, NM, 3) and Σ_k m_k Φ_k[:, a] × Φ_k[:, j] (nl, NM, NM, 3)
    mPhi: np.ndarray
    mPhiPhi: np.ndarray
    mxPhi: np.ndarray
    mPhixPhi: np.ndarray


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


#: law kinds: the μ-tip laws (PD, fixed, adaptive), joint PD, the fixed-parameter law with the
#: truth model's J_θ(θ, q_e) (a truth-side diagnostic of :mod:`flexpin.experiment`: it reads q_e),
#: a law written in Python, called back from the kernels once per evaluation: a controller of
#: the measurement (PY_MEASURED) or a torque function of the full state (PY_STATE), and a sampled
#: (digital) law (PY_HELD): its torque held between samples, at which the kernels call it back
MU_TIP, JOINT_PD, TRUE_JACOBIAN, PY_MEASURED, PY_STATE, PY_HELD = 0, 1, 2, 3, 4, 5

#: the entries of :attr:`LawData.cb` (int64) of a Python law: the C address of its callback
#: (``int64 f(int64 handle)``) and the handle it is called with, the request (CB_OUTPUT,
#: CB_JACOBIAN, CB_DIVERGED, or CB_SAMPLE: a sampled law's sample, answered with the held τ and
#: the next sample time in ``cb_out``), the flag the callback sets last when it answered (1; 2 for "has
#: diverged" to a CB_DIVERGED request), the flag set when a call failed (the kernels then stop the
#: run; the caller re-raises the law's exception), and whether the law checks its own divergence
#: after every step (a controller that overrides ``diverged``)
CB_ADDRESS, CB_HANDLE, CB_MODE, CB_DONE, CB_FAILED, CB_CHECKS = 0, 1, 2, 3, 4, 5
CB_OUTPUT, CB_JACOBIAN, CB_DIVERGED, CB_SAMPLE = 0, 1, 2, 3


class LawData(NamedTuple):
    """A built-in torque law packed for the kernels (see the controllers' ``_law_data``)."""

    kind: int  #: MU_TIP, JOINT_PD or TRUE_JACOBIAN
    rcd: RigidChain  #: the controller's rigid chain (F(θ), Ĵ_θ)
    tcd: RigidChain  #: the trajectory's rigid chain (ρ_d)
    th0: np.ndarray  #: cycloidal joint path θ(0), θ(T), T
    thT: np.ndarray
    T: float
    mu: float
    Lam: np.ndarray
    Kd: np.ndarray
    Gam: np.ndarray
    a_fixed: np.ndarray  #: â of a non-adaptive law (zeros for PD)
    zero_ff: bool
    adaptive: bool
    as_printed: bool
    Kp_joint: np.ndarray  #: joint PD gains
    Kd_joint: np.ndarray
    fcd: ChainData  #: the arm's (flexible) chain, for TRUE_JACOBIAN (else any chain, unused)
    #: a Python law's callback (CB_* entries; zeros for a built-in law)
    cb: np.ndarray
    #: what the kernel hands a Python law: [t, q (n), q̇ (n), z (n_z), ρ (6), ρ̇ (6)]
    cb_in: np.ndarray
    #: what it answers: [τ (n_joints), ż (n_z)] (read as τ, ż at t in a Jacobian request)
    cb_out: np.ndarray
    #: its Jacobian rows [τ; ż]: columns [∂/∂y (2 n_joints + 12) | ∂/∂z | ∂/∂t] of a PY_MEASURED
    #: law (y = col{θ, θ̇, ρ, ρ̇}), [∂/∂q (n) | ∂/∂q̇ (n) | ∂/∂t] of a PY_STATE law
    cb_jac: np.ndarray


def no_callback() -> tuple:
    """The callback fields (cb, cb_in, cb_out, cb_jac) of a built-in law: empty, of the types a
    Python law's have (one compiled specialisation for every law)."""
    return np.zeros(6, dtype=np.int64), np.zeros(0), np.zeros(0), np.zeros((0, 0))
