"""flexpin: flexible-link manipulators carrying large uncertain payloads (Damaren 1996).

The public API::

    import flexpin
    arm = flexpin.srms(payload=flexpin.Payload.paper())
    result = flexpin.simulate(arm, torque, t_final=20.0)

The package is layered, each subpackage importing only those below it (enforced by the
import-linter contract in ``pyproject.toml``)::

    cli  →  study  →  scenario  →  experiment  →  viz | analysis  →  sim  →  control  →  model  →  _kernels
"""

from .analysis import LinearSystem, Modes, PassivityResult, linearize, modes, mu_star, passivity
from .control import (
    AdaptiveController,
    Controller,
    CycloidalTrajectory,
    Desired,
    DigitalLoop,
    ElasticPayloadModel,
    FixedParameterController,
    JointPDController,
    Measurement,
    TorqueFunction,
    PaperGains,
    PDController,
    RigidPayloadModel,
    make_controller,
    regressor,
    table2,
)
from .errors import FlexpinError, InputError, SimulationDiverged, SingularityError
from .experiment import reproduce, run_case, summarize, write_case
from .model import (
    Beam,
    FlexibleArm,
    P_t,
    P_t_dot,
    P_t_inv,
    Payload,
    RigidKinematics,
    S,
    arm_from_description,
    beta_L,
    cross_op,
    euler_321,
    rotation_321,
    skew,
    planar_two_link,
    srms,
    srms_beams,
    srms_urdf_path,
)
from .scenario import RunInterrupted, Scenario, check_scenario, load_scenario, run
from .sim import Result, load_result, save_result, simulate
from .study import SweepIncomplete, SweepInterrupted, SweepResult, load_sweep, sweep

__version__ = "0.1.0"

__all__ = [
    "TorqueFunction",
    "DigitalLoop",
    "FlexpinError",
    "InputError",
    "SimulationDiverged",
    "SingularityError",
    "P_t",
    "P_t_dot",
    "P_t_inv",
    "RigidKinematics",
    "S",
    "euler_321",
    "rotation_321",
    "skew",
    "Beam",
    "beta_L",
    "srms_beams",
    "Payload",
    "cross_op",
    "CycloidalTrajectory",
    "Desired",
    "table2",
    "FlexibleArm",
    "arm_from_description",
    "planar_two_link",
    "srms",
    "srms_urdf_path",
    "Controller",
    "Measurement",
    "Result",
    "simulate",
    "sweep",
    "load_sweep",
    "SweepResult",
    "SweepInterrupted",
    "SweepIncomplete",
    "load_result",
    "save_result",
    "AdaptiveController",
    "JointPDController",
    "FixedParameterController",
    "PaperGains",
    "PDController",
    "make_controller",
    "regressor",
    "ElasticPayloadModel",
    "RigidPayloadModel",
    "reproduce",
    "run_case",
    "summarize",
    "write_case",
    "RunInterrupted",
    "Scenario",
    "check_scenario",
    "load_scenario",
    "run",
    "LinearSystem",
    "Modes",
    "PassivityResult",
    "linearize",
    "modes",
    "mu_star",
    "passivity",
]
