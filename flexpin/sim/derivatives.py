"""Pinocchio's derivative pass on the arm's fine model, as the Jacobian of the closed loop takes it."""

from __future__ import annotations

import pinocchio as pin

from ..model.arm import FlexibleArm


def _pinocchio_derivatives(arm: FlexibleArm, q, v, qdd) -> tuple:
    """Pinocchio's derivative pass on the fine model at (q, q̇, q̈) and the tip-frame quantities it
    leaves: (∂RNEA/∂q_fine, ∂RNEA/∂v_fine, tip rotation, LOCAL tip twist, LOCAL tip Jacobian, its
    velocity derivatives)."""
    T = arm.T
    return _pinocchio_derivatives_fine(arm, T @ q, T @ v, T @ qdd)


def _pinocchio_derivatives_fine(arm: FlexibleArm, qf, vf, af) -> tuple:
    """:func:`_pinocchio_derivatives` at the fine model's coordinates (qf, vf, af) = T (q, q̇, q̈)."""
    m, d, ee = arm.model, arm.data, arm.ee_id
    dtau_q, dtau_v, _ = pin.computeRNEADerivatives(m, d, qf, vf, af)
    Mt = pin.updateFramePlacement(m, d, ee)
    nu = pin.getFrameVelocity(m, d, ee, pin.LOCAL).vector
    dnu_dq, _ = pin.getFrameVelocityDerivatives(m, d, ee, pin.LOCAL)
    Jb = pin.getFrameJacobian(m, d, ee, pin.LOCAL)
    return dtau_q, dtau_v, Mt.rotation, nu, Jb, dnu_dq


def _fine_derivatives(arm: FlexibleArm, q, v, qdd) -> tuple:
    """:func:`_pinocchio_derivatives` as the compiled Jacobian takes them: (∂RNEA/∂q_fine,
    ∂RNEA/∂v_fine, T by rows, tip rotation, LOCAL tip twist, LOCAL tip Jacobian, its velocity
    derivatives)."""
    dtau_q, dtau_v, R, nu, Jb, dnu_dq = _pinocchio_derivatives(arm, q, v, qdd)
    return dtau_q, dtau_v, arm._T_csr, R, nu, Jb, dnu_dq
