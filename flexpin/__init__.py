"""flexpin: flexible-link manipulators carrying large uncertain payloads (Damaren 1996).

The public API::

    import flexpin
    arm = flexpin.srms(payload=flexpin.Payload.paper())
    result = flexpin.simulate(arm, torque, t_final=20.0)
"""
from .errors import FlexpinError, InputError, SimulationDiverged, SingularityError
from .kinematics import P_t, P_t_dot, P_t_inv, RigidKinematics, S, euler_321, rotation_321, skew
from .modes import Beam, beta_L, srms_beams
from .payload import Payload, cross_op
from .trajectory import CycloidalTrajectory, Desired, table2
from .arm import FlexibleArm, arm_from_description, srms, srms_urdf_path
from .interfaces import Controller, Measurement
from .joint_pd import JointPDController
from .simulate import Result, simulate
from .results import load_result, save_result
from .control import (AdaptiveController, FixedParameterController, PaperGains, PDController,
                      make_controller, regressor)
from .approx import ElasticPayloadModel, RigidPayloadModel
from .experiment import reproduce, run_case, summarize, write_case
from .scenario import RunInterrupted, Scenario, check_scenario, load_scenario, run

__version__ = "0.1.0"

__all__ = [
    "FlexpinError", "InputError", "SimulationDiverged", "SingularityError",
    "P_t", "P_t_dot", "P_t_inv", "RigidKinematics", "S", "euler_321", "rotation_321", "skew",
    "Beam", "beta_L", "srms_beams", "Payload", "cross_op",
    "CycloidalTrajectory", "Desired", "table2",
    "FlexibleArm", "arm_from_description", "srms", "srms_urdf_path",
    "Controller", "Measurement", "Result", "simulate", "load_result", "save_result",
    "AdaptiveController", "JointPDController", "FixedParameterController", "PaperGains", "PDController", "make_controller",
    "regressor", "ElasticPayloadModel", "RigidPayloadModel", "reproduce", "run_case", "summarize", "write_case",
    "RunInterrupted", "Scenario", "check_scenario", "load_scenario", "run",
]
