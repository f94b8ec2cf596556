"""A scenario's URDF file: parsed by Pinocchio with clear errors, and its names checked.

``robot.urdf`` of a scenario is read once to validate it: a missing file, malformed XML, a root
that is not ``<robot>`` or a model urdfdom rejects is an :class:`~flexpin.errors.InputError`
naming the field (urdfdom's stderr chatter becomes its one-line reason), and an end-effector
frame or flexible link that is not in the file is one with the closest name as a hint.
"""

from __future__ import annotations

import difflib
import sys
from pathlib import Path

from ..errors import InputError
from . import validate as V


def _parse_urdf(path: str, field_: str):
    """pinocchio.Model of a URDF, with urdfdom's stderr chatter turned into a one-line error."""
    import os
    import tempfile
    import xml.etree.ElementTree as ET

    import pinocchio as pin

    p = Path(path)
    if not p.is_file():
        raise InputError(f"{field_}: file not found: {p}")
    try:
        root = ET.parse(p).getroot()
    except ET.ParseError as exc:
        raise InputError(f"{field_}: {p.name} is not well-formed XML: {exc}") from exc
    except OSError as exc:
        raise InputError(f"{field_}: cannot read {p}: {exc.strerror or exc}") from exc
    if root.tag != "robot":
        raise InputError(f"{field_}: {p.name} is not a URDF (its root element is <{root.tag}>, not <robot>)")
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as cap:
        os.dup2(cap.fileno(), 2)
        try:
            model = pin.buildModelFromUrdf(str(p))
            err = None
        except Exception as exc:  # pinocchio: ValueError/RuntimeError
            model, err = None, exc
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        cap.seek(0)
        chatter = cap.read().decode("utf-8", "replace")
    if model is None:
        lines = [ln.strip()[len("Error:") :].strip() for ln in chatter.splitlines() if ln.strip().startswith("Error:")]
        why = lines[0] if lines else V.one_line(err)
        raise InputError(f"{field_}: {p.name} is not a valid URDF: {V.one_line(why)}")
    return model


def _check_names(model, robot, path: str, controlled: bool = True) -> None:
    """Check ``robot.ee_frame`` and the flexible links of a :class:`~flexpin.scenario.schema.RobotSpec`
    against the frames of ``model`` (the pinocchio.Model of the file at ``path``)."""
    import pinocchio as pin

    frames = [f.name for f in model.frames]
    links = [f.name for f in model.frames if f.type == pin.FrameType.BODY]
    name = Path(path).name
    if robot.ee_frame not in frames:
        close = difflib.get_close_matches(robot.ee_frame, frames, n=1)
        hint = f"did you mean {close[0]!r}? " if close else ""
        raise InputError(
            f"robot.ee_frame: no frame named {robot.ee_frame!r} in {name}; {hint}frames: {', '.join(frames[1:])}"
        )
    for link in robot.beams:
        if link not in links:
            close = difflib.get_close_matches(link, links, n=1)
            hint = f"did you mean {close[0]!r}? " if close else ""
            raise InputError(
                f"robot.flexible.{link}: no link named {link!r} in {name}; {hint}links: {', '.join(links)}"
            )
    if controlled and model.nv < 6:
        raise InputError(
            f"robot: the mu-tip controller needs at least 6 actuated joints (a 6-dof tip pose); {name} has {model.nv}"
        )
