"""The truth model: kinematics, assumed modes, payload and the flexible arm (paper eqs. 1–5, Tables 1–2).

* :mod:`.kinematics` — ρ = F(θ), J_θ(θ, 0), the 3-2-1 angles, S, P_t, Ṗ_t (eq. 3);
* :mod:`.beam` — :class:`Beam`: exact clamped-free shapes, modal mass and stiffness (Table 1);
* :mod:`.payload` — :class:`Payload`: m_t, c_t, J_t ↔ the parameters a and M_t (eq. 5);
* :mod:`.arm` — :class:`FlexibleArm`: URDF + flexible links + payload → M(q), h, K, D, the tip
  (eq. 1), on a fine Pinocchio model (:mod:`.fine_model`) and its compiled twin
  (:mod:`.packing` packs it for :mod:`flexpin._kernels`);
* :mod:`.urdf_tags` — flexible links declared in the URDF (``<flexpin:beam>``, namespace
  ``https://flexpin.dev/urdf``);
* :mod:`.presets` — the SRMS (its URDF is package data: ``flexpin.model.urdf``).
"""

from .arm import DEFAULT_QUADRATURE, FlexibleArm, FlexibleLink
from .beam import Beam, beta_L, srms_beams
from .kinematics import P_t, P_t_dot, P_t_inv, RigidKinematics, S, euler_321, rotation_321, skew
from .payload import PARAM_NAMES, Payload, cross_op, mass_matrix_from_params
from .presets import arm_from_description, planar_two_link, srms, srms_urdf_path

__all__ = [
    "DEFAULT_QUADRATURE",
    "FlexibleArm",
    "FlexibleLink",
    "Beam",
    "beta_L",
    "srms_beams",
    "P_t",
    "P_t_dot",
    "P_t_inv",
    "RigidKinematics",
    "S",
    "euler_321",
    "rotation_321",
    "skew",
    "PARAM_NAMES",
    "Payload",
    "cross_op",
    "mass_matrix_from_params",
    "arm_from_description",
    "planar_two_link",
    "srms",
    "srms_urdf_path",
]
