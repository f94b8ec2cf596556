"""Scenario files: a whole run described in TOML, loaded into typed frozen dataclasses and run.

* :mod:`.schema` — the dataclasses (:class:`Scenario` and its tables), defaults = the paper's run;
* :mod:`.load` — TOML/dict → :class:`Scenario` (:func:`load_scenario`), one-line errors;
* :mod:`.validate` — the field checks those errors come from;
* :mod:`.prepare` — model-level checks short of simulating (:func:`check_scenario`);
* :mod:`.run` — :func:`run`: each case in turn, files written atomically;
* :mod:`.interrupts` — Ctrl-C / SIGTERM leave complete files or none;
* :mod:`.commands` — ``flexpin run`` and ``flexpin check``.
"""

from .commands import add_cli, scenario_from_args
from .load import load_scenario, packaged_scenarios, read_scenario_dict, scenario_from_dict
from .checks import Prepared, check_scenario, output_dir, prepare
from .runner import RunInterrupted, run, write_outputs
from .schema import ControllerSpec, IntegratorSpec, OutputSpec, PayloadSpec, RobotSpec, Scenario, TrajectorySpec

__all__ = [
    "add_cli",
    "scenario_from_args",
    "load_scenario",
    "packaged_scenarios",
    "read_scenario_dict",
    "scenario_from_dict",
    "Prepared",
    "check_scenario",
    "output_dir",
    "prepare",
    "RunInterrupted",
    "run",
    "write_outputs",
    "ControllerSpec",
    "IntegratorSpec",
    "OutputSpec",
    "PayloadSpec",
    "RobotSpec",
    "Scenario",
    "TrajectorySpec",
]
