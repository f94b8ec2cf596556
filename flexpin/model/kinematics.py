"""Rigid kinematics in ρ-coordinates: F(θ), J_θ(θ), the 3-2-1 Euler angles, S, P_t, Ṗ_t.

Conventions (SPEC §1, paper eqs. 2–3)
-------------------------------------
ρ = [x, y, z, ψ1, ψ2, ψ3]: position of the end-effector frame F_{N+1} in F0 and a 3-2-1
Euler sequence with R = Rz(ψ3)·Ry(ψ2)·Rx(ψ1) the rotation taking F_{N+1} components to F0,
so that C_{N+1,0} = Rᵀ.  The body twist ν_t = col{v_t, ω_t} (both in F_{N+1}) is
ν_t = P_t(ρ) ρ̇ with P_t = diag{C_{N+1,0}, S(ψ)}, S mapping Euler rates to body angular
velocity.  Pinocchio does the forward kinematics and Jacobians (C++); this module only
converts between its SE3/LOCAL quantities and ρ-coordinates.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from .._checks import vector
from .._kernels.layouts import EULER_SINGULAR_COS  # |cos ψ2| below this: the Euler singularity (|ψ2| = π/2)
from ..errors import InputError, SingularityError
from .packing import rigid_chain_data


def floats_of(x) -> list:
    """The entries of a small vector as Python floats: the matrices here and the controllers'
    products are built from scalar arithmetic, about 3× faster on floats than on numpy scalars,
    with the same IEEE double results."""
    return x.tolist() if type(x) is np.ndarray and x.ndim == 1 else [float(v) for v in x]


def skew(w: np.ndarray) -> np.ndarray:
    """The 3×3 cross-product matrix w^× with w^× u = w × u.

    Parameters
    ----------
    w : ndarray (3,)

    Returns
    -------
    ndarray (3, 3)
    """
    w0, w1, w2 = floats_of(w)
    return np.array((0.0, -w2, w1, w2, 0.0, -w0, -w1, w0, 0.0)).reshape(3, 3)


def rotation_321(psi: np.ndarray) -> np.ndarray:
    """R = Rz(ψ3) Ry(ψ2) Rx(ψ1): end-effector components → F0 components.

    Parameters
    ----------
    psi : ndarray (3,)
        [ψ1 ψ2 ψ3] (rad).

    Returns
    -------
    ndarray (3, 3)
    """
    p1, p2, p3 = floats_of(psi)
    c1, s1 = math.cos(p1), math.sin(p1)
    c2, s2 = math.cos(p2), math.sin(p2)
    c3, s3 = math.cos(p3), math.sin(p3)
    return np.array(
        (
            c3 * c2,
            c3 * s2 * s1 - s3 * c1,
            c3 * s2 * c1 + s3 * s1,
            s3 * c2,
            s3 * s2 * s1 + c3 * c1,
            s3 * s2 * c1 - c3 * s1,
            -s2,
            c2 * s1,
            c2 * c1,
        )
    ).reshape(3, 3)


def euler_321(R: np.ndarray) -> np.ndarray:
    """Euler angles ψ = [ψ1, ψ2, ψ3] of R = Rz(ψ3)Ry(ψ2)Rx(ψ1), with ψ2 ∈ (−π/2, π/2).

    Parameters
    ----------
    R : ndarray (3, 3)
        Rotation from the end-effector frame to F0.

    Returns
    -------
    ndarray (3,)

    Raises
    ------
    SingularityError
        At the Euler singularity |ψ2| = π/2 where ψ1 and ψ3 are not defined.
    """
    s2 = -R[2, 0]
    c2 = np.hypot(R[0, 0], R[1, 0])
    if c2 < EULER_SINGULAR_COS:
        raise SingularityError(
            "tip orientation is at the 3-2-1 Euler singularity |psi2| = pi/2 "
            "(psi1 and psi3 undefined): choose a trajectory that keeps |psi2| < pi/2"
        )
    return np.array([np.arctan2(R[2, 1], R[2, 2]), np.arctan2(s2, c2), np.arctan2(R[1, 0], R[0, 0])])


def S(psi: np.ndarray) -> np.ndarray:
    """S(ψ): Euler rates ψ̇ → body-frame angular velocity ω_t = S ψ̇ (3-2-1 sequence).

    Parameters
    ----------
    psi : ndarray (3,)
        [ψ1 ψ2 ψ3] (rad).

    Returns
    -------
    ndarray (3, 3)
    """
    p1, p2 = floats_of(psi)[:2]
    c1, s1 = math.cos(p1), math.sin(p1)
    c2, s2 = math.cos(p2), math.sin(p2)
    return np.array((1.0, 0.0, -s2, 0.0, c1, s1 * c2, 0.0, -s1, c1 * c2)).reshape(3, 3)


def S_inv(psi: np.ndarray) -> np.ndarray:
    """S(ψ)⁻¹ in closed form (singular at |ψ2| = π/2; no check: see :func:`P_t_inv`)."""
    p1, p2 = floats_of(psi)[:2]
    c1, s1 = math.cos(p1), math.sin(p1)
    c2, s2 = math.cos(p2), math.sin(p2)
    t2 = s2 / c2
    return np.array((1.0, s1 * t2, c1 * t2, 0.0, c1, -s1, 0.0, s1 / c2, c1 / c2)).reshape(3, 3)


def S_dot(psi: np.ndarray, psi_dot: np.ndarray) -> np.ndarray:
    """Time derivative of :func:`S` along ψ̇."""
    c1, s1 = math.cos(psi[0]), math.sin(psi[0])
    c2, s2 = math.cos(psi[1]), math.sin(psi[1])
    d1, d2 = psi_dot[0], psi_dot[1]
    return np.array(
        [
            [0.0, 0.0, -c2 * d2],
            [0.0, -s1 * d1, c1 * c2 * d1 - s1 * s2 * d2],
            [0.0, -c1 * d1, -s1 * c2 * d1 - c1 * s2 * d2],
        ]
    )


# ---- unchecked kernels: the controllers and the integrator's hot path call these ~10⁵ times a
# run; the public P_t, P_t_inv, P_t_dot validate ρ (size, finiteness, Euler singularity) first.
def P_t_fast(rho: np.ndarray) -> np.ndarray:
    """:func:`P_t` without input checks."""
    P = np.zeros((6, 6))
    P[:3, :3] = rotation_321(rho[3:]).T
    P[3:, 3:] = S(rho[3:])
    return P


def P_t_inv_fast(rho: np.ndarray) -> np.ndarray:
    """:func:`P_t_inv` without input checks."""
    Pi = np.zeros((6, 6))
    Pi[:3, :3] = rotation_321(rho[3:])
    Pi[3:, 3:] = S_inv(rho[3:])
    return Pi


def P_t_dot_fast(rho: np.ndarray, rho_dot: np.ndarray) -> np.ndarray:
    """:func:`P_t_dot` without input checks; linear in ρ̇ (so also the directional derivative of P_t)."""
    psi, psi_dot = rho[3:], rho_dot[3:]
    C = rotation_321(psi).T
    Pd = np.zeros((6, 6))
    Pd[:3, :3] = -skew(S(psi) @ psi_dot) @ C
    Pd[3:, 3:] = S_dot(psi, psi_dot)
    return Pd


def quaternion_321(psi) -> np.ndarray:
    """Unit quaternions [x, y, z, w] of R = Rz(ψ3) Ry(ψ2) Rx(ψ1), for one or many rows of ψ.

    Parameters
    ----------
    psi : array_like (..., 3)
        [ψ1 ψ2 ψ3] (rad).

    Returns
    -------
    ndarray (..., 4)
        q = q_z(ψ3) ⊗ q_y(ψ2) ⊗ q_x(ψ1), scalar last (Pinocchio's and scipy's order), w ≥ 0.
    """
    psi = np.asarray(psi, dtype=float)
    c = np.cos(0.5 * psi)
    s = np.sin(0.5 * psi)
    c1, c2, c3 = c[..., 0], c[..., 1], c[..., 2]
    s1, s2, s3 = s[..., 0], s[..., 1], s[..., 2]
    q = np.stack(
        [
            s1 * c2 * c3 - c1 * s2 * s3,
            c1 * s2 * c3 + s1 * c2 * s3,
            c1 * c2 * s3 - s1 * s2 * c3,
            c1 * c2 * c3 + s1 * s2 * s3,
        ],
        axis=-1,
    )
    return np.where(q[..., 3:] < 0, -q, q)


def _check_rho(rho, name="rho") -> np.ndarray:
    rho = vector(rho, 6, name)
    if abs(np.cos(rho[4])) < EULER_SINGULAR_COS:
        raise SingularityError(
            f"{name}: psi2 = {rho[4]:.6g} rad is at the 3-2-1 Euler singularity |psi2| = pi/2, "
            "where S(psi) and P_t are not invertible: keep |psi2| < pi/2"
        )
    return rho


def P_t(rho) -> np.ndarray:
    """P_t(ρ) = diag{C_{N+1,0}(ρ), S(ψ)} (eq. 3): ρ̇ → body twist ν_t = col{v_t, ω_t}.

    Parameters
    ----------
    rho : array_like (6,)
        Tip pose [x y z ψ1 ψ2 ψ3] (m, rad).

    Returns
    -------
    ndarray (6, 6)
    """
    return P_t_fast(_check_rho(rho))


def P_t_inv(rho) -> np.ndarray:
    """P_t(ρ)⁻¹ (closed form: Cᵀ and S⁻¹).

    Parameters
    ----------
    rho : array_like (6,)
        Tip pose [x y z ψ1 ψ2 ψ3].

    Returns
    -------
    ndarray (6, 6)
    """
    return P_t_inv_fast(_check_rho(rho))


def P_t_dot(rho, rho_dot) -> np.ndarray:
    """Ṗ_t(ρ, ρ̇) = diag{Ċ_{N+1,0}, Ṡ}, with Ċ = −ω_t^× C and ω_t = S ψ̇.

    Parameters
    ----------
    rho, rho_dot : array_like (6,)
        Tip pose and its rate.

    Returns
    -------
    ndarray (6, 6)
    """
    return P_t_dot_fast(_check_rho(rho), vector(rho_dot, 6, "rho_dot"))


def rho_from_se3(M: pin.SE3) -> np.ndarray:
    """ρ of a frame placement ``M`` (world ← frame)."""
    return np.concatenate([M.translation, euler_321(M.rotation)])


def rho_dot_from_twist(rho: np.ndarray, nu: np.ndarray) -> np.ndarray:
    """ρ̇ = P_t(ρ)⁻¹ ν_t for a body twist ``nu`` = [v_t, ω_t] in the frame."""
    return P_t_inv(rho) @ nu


class RigidKinematics:
    """Rigid forward kinematics F(θ) and Jacobian J_θ(θ) of a Pinocchio model.

    Parameters
    ----------
    model : pinocchio.Model
        Rigid model (for the SRMS, built from ``urdf/srms.urdf``).
    ee_frame : str
        Name of the end-effector frame F_{N+1}.

    Notes
    -----
    Holds its own ``pinocchio.Data``; not thread-safe (make one per thread).
    """

    def __init__(self, model: pin.Model, ee_frame: str = "ee"):
        if not model.existFrame(ee_frame):
            names = [f.name for f in model.frames]
            raise InputError(f"ee_frame: no frame named {ee_frame!r} in the model; frames are {names}")
        self.model = model
        self.data = pin.Data(model)
        self.ee_id = model.getFrameId(ee_frame)
        self.n = model.nv
        if model.nq != model.nv:
            raise InputError("model: only joints with nq == nv (revolute/prismatic) are supported")

    def _theta(self, theta, name="theta") -> np.ndarray:
        return vector(theta, self.n, name)

    def placement(self, theta) -> pin.SE3:
        """World placement of the end-effector frame at joint angles θ."""
        theta = self._theta(theta)
        pin.framesForwardKinematics(self.model, self.data, theta)
        return self.data.oMf[self.ee_id]

    def F(self, theta) -> np.ndarray:
        """Rigid forward kinematics ρ = F(θ)."""
        return rho_from_se3(self.placement(theta))

    def body_jacobian(self, theta) -> np.ndarray:
        """Ĵ_θ = P_t J_θ: θ̇ → body twist ν_t (Pinocchio's LOCAL frame Jacobian)."""
        theta = self._theta(theta)
        return pin.computeFrameJacobian(self.model, self.data, theta, self.ee_id, pin.LOCAL).copy()

    def J_theta(self, theta) -> np.ndarray:
        """Rigid Jacobian J_θ(θ) = ∂F/∂θᵀ (Euler-rate rows: ρ̇ = J_θ θ̇)."""
        theta = self._theta(theta)
        Jb = self.body_jacobian(theta)
        # computeFrameJacobian does not update data.oMf (nor oMi): the placement must be
        # computed at this θ, not read from whatever the last kinematics call left behind.
        rho = self.F(theta)
        return P_t_inv(rho) @ Jb

    @property
    def _chain(self):
        """The compiled description of this chain (:func:`flexpin.model.packing.rigid_chain_data`),
        or None when the model is not a serial chain of 1-dof joints."""
        cd = self.__dict__.get("_chain_cd", False)
        if cd is False:
            cd = self.__dict__["_chain_cd"] = rigid_chain_data(self.model, self.ee_id)
        return cd

    def rho_derivatives(self, theta, theta_dot, theta_ddot):
        """ρ, ρ̇ = J_θ θ̇ and ρ̈ = J_θ θ̈ + J̇_θ θ̇, computed analytically.

        Uses Pinocchio's LOCAL frame acceleration ν̇_t and ρ̈ = P_t⁻¹(ν̇_t − Ṗ_t ρ̇).
        """
        theta = self._theta(theta)
        theta_dot = self._theta(theta_dot, "theta_dot")
        theta_ddot = self._theta(theta_ddot, "theta_ddot")
        rho, rho_dot, rho_ddot = self._rho_derivatives(theta, theta_dot, theta_ddot)
        if rho[4] != rho[4]:  # NaN: the kernel's mark of the Euler singularity
            euler_321(self.data.oMf[self.ee_id].rotation)  # raises SingularityError, explained
        _check_rho(rho)
        return rho, rho_dot, rho_ddot

    def _rho_derivatives(self, theta: np.ndarray, theta_dot: np.ndarray, theta_ddot: np.ndarray):
        """:meth:`rho_derivatives` without input checks (the controllers' hot path)."""
        m, d = self.model, self.data
        pin.forwardKinematics(m, d, theta, theta_dot, theta_ddot)
        M = pin.updateFramePlacement(m, d, self.ee_id)
        nu = pin.getFrameVelocity(m, d, self.ee_id, pin.LOCAL).vector
        nu_dot = pin.getFrameAcceleration(m, d, self.ee_id, pin.LOCAL).vector
        from .._kernels import plant  # (deferred for start-up time: numba's import costs ~0.3 s)

        # ρ = F(θ), ρ̇ = P_t⁻¹ ν, ρ̈ = P_t⁻¹ (ν̇ − Ṗ_t ρ̇)  (compiled; _rho_derivatives_numpy is the same in numpy)
        return plant.rho_rates_of(np.ascontiguousarray(M.rotation), M.translation, nu, nu_dot)

    def _rho_derivatives_numpy(self, theta: np.ndarray, theta_dot: np.ndarray, theta_ddot: np.ndarray):
        """Reference numpy implementation of :meth:`_rho_derivatives` (for the tests)."""
        m, d = self.model, self.data
        pin.forwardKinematics(m, d, theta, theta_dot, theta_ddot)
        rho = rho_from_se3(pin.updateFramePlacement(m, d, self.ee_id))
        nu = pin.getFrameVelocity(m, d, self.ee_id, pin.LOCAL).vector
        nu_dot = pin.getFrameAcceleration(m, d, self.ee_id, pin.LOCAL).vector
        Pinv = P_t_inv_fast(rho)
        rho_dot = Pinv @ nu
        rho_ddot = Pinv @ (nu_dot - P_t_dot_fast(rho, rho_dot) @ rho_dot)
        return rho, rho_dot, rho_ddot
