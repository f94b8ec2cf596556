"""Model-level checks of a scenario, short of simulating: the URDF, the link names, the path
(singularities, reach), the gains, the output folder; and the prepared runs."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..control.gains import PaperGains
from ..errors import FlexpinError, InputError
from ..model.payload import Payload
from . import validate as V
from .schema import ControllerSpec, Scenario


# ============================================================================ model-level checks
@dataclass
class Prepared:
    """What a validated case runs on: the arm (with payload), the payload and the trajectory."""

    scenario: Scenario
    arm: Any
    payload: Payload
    trajectory: Any


def prepare(scenario: Scenario) -> list[Prepared]:
    """Build the arm and trajectory of every case and run the model-level checks.

    Checks URDF existence and syntax, link and frame names, beam lengths against the URDF,
    joint-vector lengths, and the prescribed path against kinematic and Euler singularities
    (:func:`flexpin.scenario.validate.check_path`; with ``trajectory.drive = "prescribed"`` the Euler
    singularity of the tip angles only: no law inverts J_θ, and any number of joints).  Simulates
    nothing, writes nothing.

    Raises
    ------
    InputError, SingularityError
    """
    out = []
    for i, c in enumerate(scenario.expand()):
        pre = f"cases[{i}]." if scenario.cases else ""
        try:
            prescribed = c.trajectory.drive == "prescribed"  # (no controller: any number of joints)
            payload = c.payload.build()
            arm = c.robot.build(payload, controlled=not prescribed)
            traj = c.trajectory.build(arm.rigid)
            V.check_path(arm.rigid, traj.joint, c.trajectory.duration, kinematic=not prescribed)
            if prescribed:
                _check_no_controller(c.controller)
            else:
                _check_gains(c.controller, payload, traj)
        except FlexpinError as exc:
            raise type(exc)(V.one_line(f"{pre}{exc}")) from exc
        out.append(Prepared(c, arm, payload, traj))
    return out


def _check_no_controller(ctl: ControllerSpec) -> None:
    """A prescribed run has no controller: a non-default one (Python API) would be ignored silently."""
    if ctl != ControllerSpec():
        raise InputError(
            "controller: not used with trajectory.drive = 'prescribed' (the joints follow the path exactly); "
            "leave the controller at its default, or set trajectory.drive = 'controller'"
        )


def _check_gains(ctl: ControllerSpec, payload: Payload, trajectory) -> None:
    """Design the gains as the controllers will (paper formulas, the true payload) so that their
    objections — e.g. a path that does not excite a parameter of Γ's integral — come before the run."""
    g = ctl.gains()
    m = g.pop("design_payload_mass", None)
    try:
        PaperGains.design(payload if m is None else payload.scaled(m), trajectory, **g)
    except InputError as exc:
        msg = str(exc)
        raise InputError(V.one_line("controller." + msg[len("gains.") :] if msg.startswith("gains.") else msg)) from exc


def _initial_q(prep: "Prepared") -> np.ndarray | None:
    """q(0) = col{θ(0) of the path, q_e = 0} (the arm at rest on the path), or None for θ(0) = 0."""
    th = np.asarray(prep.trajectory.theta_start, dtype=float)
    if not np.any(th != 0.0):
        return None
    return np.concatenate([th, np.zeros(prep.arm.nq - th.size)])


def output_dir(scenario: Scenario, out=None) -> Path | None:
    """The folder results go to: ``out`` if given, else ``output.dir``, else None (not saved)."""
    d = out if out is not None else scenario.output.dir
    return None if d is None else Path(d).expanduser()


def check_scenario(scenario: Scenario, out=None) -> list[Prepared]:
    """Every check short of simulating: :func:`prepare` plus a writable output folder.

    Parameters
    ----------
    scenario : Scenario
    out : path, optional
        Output folder overriding ``scenario.output.dir``.

    Returns
    -------
    list of Prepared
        One per case: the arm, payload and trajectory built and checked.
    """
    prepared = prepare(scenario)
    d = output_dir(scenario, out)
    if d is not None:
        V.check_writable_dir(d, "--out" if out is not None else "output.dir")
    return prepared
