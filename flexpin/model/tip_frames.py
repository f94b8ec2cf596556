"""The end-effector frame and the deformed links of a :class:`~flexpin.model.arm.FlexibleArm`.

ρ = [x y z ψ1 ψ2 ψ3] of the flexible tip F_{N+1} (3-2-1 angles), its body twist ν_t and
ρ̇ = P_t⁻¹(ρ) ν_t, the Jacobians J_θ(θ, q_e), J_e(θ, q_e) = ∂ρ/∂q, and the world placement of a
flexible link's deformed centreline (for the viewer).  Computed by Pinocchio on the arm's fine
model (q_fine = T q), or by the compiled chain's tip kinematics where the arm has one.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..errors import InputError
from .fine_model import FlexibleLink, _zyx, rho_dot_from_twist_unchecked
from .kinematics import P_t_inv, rho_from_se3


class TipFrames:
    """Tip-frame and centreline kinematics of :class:`~flexpin.model.arm.FlexibleArm` (a mixin:
    it reads the arm's fine Pinocchio model and data, its map T, its end-effector frame id, its
    flexible links and its compiled chain)."""

    def tip_placement(self, q) -> pin.SE3:
        """World placement of the end-effector frame for the flexible configuration q."""
        q = self._q(q)
        pin.framesForwardKinematics(self.model, self.data, self._fine(q))
        return pin.SE3(self.data.oMf[self.ee_id])

    def tip_pose(self, q) -> np.ndarray:
        """ρ(θ, q_e)."""
        return rho_from_se3(self.tip_placement(q))

    def tip_twist(self, q, v) -> np.ndarray:
        """Body twist ν_t = col{v_t, ω_t} of F_{N+1} (expressed in F_{N+1})."""
        q = self._q(q)
        v = self._q(v, "v")
        pin.forwardKinematics(self.model, self.data, self._fine(q), self._fine(v))
        return pin.getFrameVelocity(self.model, self.data, self.ee_id, pin.LOCAL).vector.copy()

    def tip_velocity(self, q, v) -> np.ndarray:
        """ρ̇ = J_θ θ̇ + J_e q̇_e."""
        q = self._q(q)
        nu = self.tip_twist(q, v)
        pin.updateFramePlacements(self.model, self.data)
        return P_t_inv(rho_from_se3(self.data.oMf[self.ee_id])) @ nu

    def tip_state(self, q, v) -> tuple[np.ndarray, np.ndarray]:
        """(ρ, ρ̇) in one kinematics pass."""
        return self._tip_state(self._q(q), self._q(v, "v"))

    def _tip_state(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        cd = self._chain
        if cd is not None:
            rho, rho_dot, _, _ = self._kernels.chain_tip_state(cd, q, v)
            if rho[4] == rho[4]:
                return rho, rho_dot
        m, d = self.model, self.data
        pin.forwardKinematics(m, d, self.T @ q, self.T @ v)
        M = pin.updateFramePlacement(m, d, self.ee_id)
        rho = rho_from_se3(M)
        nu = pin.getFrameVelocity(m, d, self.ee_id, pin.LOCAL).vector
        return rho, rho_dot_from_twist_unchecked(rho, nu, M.rotation)

    def _tip_state_at_singularity(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(ρ, ρ̇) with the angle entries NaN: the tip position and velocity where the 3-2-1 angles
        are undefined (|ψ2| = π/2; an output sample there must not stop a run)."""
        m, d = self.model, self.data
        pin.forwardKinematics(m, d, self.T @ q, self.T @ v)
        M = pin.updateFramePlacement(m, d, self.ee_id)
        nu = pin.getFrameVelocity(m, d, self.ee_id, pin.LOCAL).vector
        rho = np.concatenate([M.translation, np.full(3, np.nan)])
        return rho, np.concatenate([M.rotation @ nu[:3], np.full(3, np.nan)])

    def tip_state_derivatives(self, q, v) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(ρ, ρ̇, J, ∂ρ̇/∂q) with J = ∂ρ/∂q = ∂ρ̇/∂q̇ = [J_θ, J_e] (6 × nq).

        ∂ρ̇/∂q = P_t⁻¹ ∂ν_t/∂q + ∂(P_t⁻¹(ρ) ν_t)/∂ρ · J, with ∂ν_t/∂q from Pinocchio's
        frame-velocity derivatives (LOCAL) and the ψ-dependence of P_t⁻¹ by central differences
        of its closed form.  Used by the integrator's Jacobian.
        """
        return self._tip_state_derivatives(self._q(q), self._q(v, "v"))

    def _tip_state_derivatives(self, q: np.ndarray, v: np.ndarray):
        m, d, T = self.model, self.data, self.T
        qf, vf = T @ q, T @ v
        pin.computeForwardKinematicsDerivatives(m, d, qf, vf, np.zeros(m.nv))
        pin.computeJointJacobians(m, d, qf)
        Mt = pin.updateFramePlacement(m, d, self.ee_id)
        rho = rho_from_se3(Mt)
        nu = pin.getFrameVelocity(m, d, self.ee_id, pin.LOCAL).vector.copy()
        J, drho_dot_dq = self._tip_derivatives_after_rnea(rho, nu)
        return rho, rho_dot_from_twist_unchecked(rho, nu, Mt.rotation), J, drho_dot_dq

    def tip_jacobians(self, q) -> tuple[np.ndarray, np.ndarray]:
        """(J_θ(θ, q_e), J_e(θ, q_e)): ∂ρ/∂θᵀ and ∂ρ/∂q_eᵀ (Euler-rate rows)."""
        q = self._q(q)
        m, d = self.model, self.data
        # computeFrameJacobian leaves data.oMi/oMf stale: use the joint-Jacobian pass, which
        # runs the forward kinematics, then the frame placement and its LOCAL Jacobian.
        pin.computeJointJacobians(m, d, self._fine(q))
        rho = rho_from_se3(pin.updateFramePlacement(m, d, self.ee_id))
        Jb = pin.getFrameJacobian(m, d, self.ee_id, pin.LOCAL) @ self.T
        J = P_t_inv(rho) @ Jb
        return J[:, : self.n_joints], J[:, self.n_joints :]

    def link_centreline(self, q, link: str, stations) -> tuple[np.ndarray, np.ndarray]:
        """World positions and rotations of a flexible link's deformed centreline.

        Parameters
        ----------
        q : array_like (nq,)
        link : str
            Name of a flexible link.
        stations : array_like
            Positions x along the undeformed beam (0 ≤ x ≤ L).

        Returns
        -------
        p : ndarray (len(stations), 3)
        R : ndarray (len(stations), 3, 3)
            Orientation of the deformed cross-section (beam x axis along the centreline).
        """
        q = self._q(q)
        lk = self._link(link)
        pin.framesForwardKinematics(self.model, self.data, self._fine(q))
        root = self.data.oMi[self._fine_joint_of(lk)] * lk.beam_placement
        qe = q[lk.coord_slice]
        Phi, Th = lk.beam.shapes(stations)
        p, R = [], []
        for x, P, Tt in zip(np.atleast_1d(stations), Phi, Th):
            u, r = P @ qe, Tt @ qe
            Rl = _zyx(r[2], r[1], r[0])
            p.append(root.act(np.array([x, 0.0, 0.0]) + u))
            R.append(root.rotation @ Rl)
        return np.array(p), np.array(R)

    def _link(self, name: str) -> FlexibleLink:
        for lk in self.links:
            if lk.name == name:
                return lk
        raise InputError(f"link: {name!r} is not a flexible link; flexible links are {[lk.name for lk in self.links]}")

    def _fine_joint_of(self, lk: FlexibleLink) -> int:
        return self.model.getJointId(self.urdf_model.names[lk.rigid_joint])
