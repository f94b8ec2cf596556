"""The control laws and what they track (paper eqs. 6–30).

* :mod:`.base` — :class:`Controller` and the :class:`Measurement` it sees (θ, θ̇, ρ, ρ̇; never q_e);
* :mod:`.trajectory`, :mod:`.waypoints` — the prescribed motion ρ_d(t) from a joint path;
* :mod:`.regressor` — the payload regressor W (eq. 9) and the body-frame algebra (eqs. 4, 5);
* :mod:`.gains` — Λ, K_d, Γ, μ of §4 (:class:`PaperGains`) and the divergence bounds;
* :mod:`.mu_tip` — the μ-tip laws' machinery (eqs. 28–30, 25), :mod:`.mu_tip_jacobian` its
  analytic Jacobian in numpy, :mod:`.paper_laws` the three cases of §4: PD, fixed, adaptive;
* :mod:`.joint_pd` — a joint-space PD (a baseline, and a compiled-path example);
* :mod:`.approx` — the large-payload approximate model of eqs. (6)–(7), for analysis and tests.
* :mod:`.law_packing` — a law packed for the compiled kernels (one ``LawData`` type for all).
"""

from .approx import ElasticPayloadModel, RigidPayloadModel
from .base import Controller, Measurement, TorqueFunction
from .gains import DivergenceBounds, PaperGains, gamma_integral, nu_d_history
from .joint_pd import JointPDController
from .mu_tip import MuTipController, MuTipTerms
from .digital import DigitalLoop, SampledLaw
from .paper_laws import CONTROLLERS, AdaptiveController, FixedParameterController, PDController, make_controller
from .payload_regressor import cross_op_right, mass_times, regressor
from .trajectory import TABLE2_PAPER, CycloidalTrajectory, Desired, table2
from .waypoints import WaypointTrajectory

__all__ = [
    "ElasticPayloadModel",
    "RigidPayloadModel",
    "Controller",
    "Measurement",
    "TorqueFunction",
    "DivergenceBounds",
    "PaperGains",
    "gamma_integral",
    "nu_d_history",
    "JointPDController",
    "CONTROLLERS",
    "AdaptiveController",
    "FixedParameterController",
    "MuTipController",
    "MuTipTerms",
    "PDController",
    "make_controller",
    "DigitalLoop",
    "SampledLaw",
    "cross_op_right",
    "mass_times",
    "regressor",
    "TABLE2_PAPER",
    "CycloidalTrajectory",
    "Desired",
    "table2",
    "WaypointTrajectory",
]
