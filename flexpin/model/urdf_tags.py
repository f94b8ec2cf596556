"""Flexible links declared in the URDF: the ``<flexpin:beam>`` element.

A link of a URDF becomes a flexible beam (:class:`~flexpin.model.beam.Beam`) when it carries one
element of the flexpin namespace, declared on ``<robot>``::

    <robot name="arm" xmlns:flexpin="https://flexpin.dev/urdf">
      <link name="link2">
        <inertial> … </inertial>
        <flexpin:beam rho_A="25.0782" EI_y="4.61712e6" EI_z="4.61712e6" EA="3.21259e9"
                      rho_J="7.20845e-2" GJ="2.32679e6" n_bending="2" stretch="true"
                      torsion="true" damping_ratio="0"/>
      </link>

Attributes (SI units, those of :class:`~flexpin.model.beam.Beam`): ``rho_A``, ``EI_y``, ``EI_z``
are required; ``EA`` is required unless ``stretch="false"``, ``rho_J`` and ``GJ`` unless
``torsion="false"`` (the rules of a scenario's ``[robot.flexible.<link>]`` table);
``n_bending`` (integer 0 … 6, default 2), ``stretch`` and ``torsion`` (``true``/``false``/``1``/``0``,
default true), ``damping_ratio`` (in [0, 1), default 0), ``geometric_stiffening`` (boolean, default
false; needs the stretch mode) and ``n_stretch`` (axial modes, integer 1 … 6, default 1).  The beam length is the URDF's geometry:
the distance from the link's joint to its outboard joint, or to the end-effector frame on the last
link; an optional ``length`` attribute must agree with it.

URDF parsers ignore elements they do not know (urdfdom, hence Pinocchio, and yourdfpy load a
tagged file as the untagged one), so the file stays a plain URDF for every other tool.  The
namespace URI :data:`NAMESPACE` is an identifier, never fetched; it is stable across versions.
"""

from __future__ import annotations

import difflib
import math
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin

from ..errors import InputError
from .beam import Beam, required_properties

__all__ = ["NAMESPACE", "TAG", "beam_axis", "read_beam_tags", "tagged_links"]

#: Namespace URI of flexpin's URDF elements (declare ``xmlns:flexpin="https://flexpin.dev/urdf"``).
NAMESPACE = "https://flexpin.dev/urdf"
#: Clark name of the beam element, ``{NAMESPACE}beam``.
TAG = f"{{{NAMESPACE}}}beam"

_FLOATS = ("length", "rho_A", "EI_y", "EI_z", "EA", "rho_J", "GJ")
_BOOLS = ("stretch", "torsion", "geometric_stiffening")
_ATTRIBUTES = _FLOATS + ("n_bending", "n_stretch", "stretch", "torsion", "damping_ratio", "geometric_stiffening")
_TRUE, _FALSE = ("true", "1"), ("false", "0")
_INT_RE = re.compile(r"^\s*\+?\d+\s*$")


def beam_axis(model: pin.Model, link: str, ee_frame: str, where: str) -> tuple[int, np.ndarray, str]:
    """The joint carrying a link and the vector along which its beam runs.

    Parameters
    ----------
    model : pinocchio.Model
        The rigid model of the URDF.
    link : str
        Link (BODY frame) name.
    ee_frame : str
        The end-effector frame (the beam's end on a link with no outboard joint).
    where : str
        Prefix of the error messages (``"flexible['link2']"``, ``"urdf: arm.urdf, link 'link2'"``).

    Returns
    -------
    joint : int
        Pinocchio joint id of the link.
    d : ndarray (3,)
        Offset, in the joint frame, of the outboard joint or of ``ee_frame``: the beam axis, |d| = L.
    what : str
        Which offset ``d`` is (for error messages).
    """
    body = {f.name: f for f in model.frames if f.type == pin.FrameType.BODY}
    if link not in body:
        raise InputError(f"{where}: no link named {link!r} in the URDF; links are {sorted(body)}")
    j = body[link].parentJoint
    if j == 0:
        raise InputError(f"{where}: the fixed base link cannot be flexible")
    parent = model.frames[body[link].parentFrame]
    # (a URDF fixed joint is a FIXED_JOINT frame on the moving joint j; a model built by hand may
    # hang the body frame on the universe frame, which Pinocchio also types FIXED_JOINT)
    if parent.type == pin.FrameType.FIXED_JOINT and parent.parentJoint == j:
        raise InputError(
            f"{where}: the link hangs on the fixed joint {parent.name!r}; a flexible link must be the child of a "
            "moving joint"
        )
    kids = [c for c in range(1, model.njoints) if model.parents[c] == j]
    if len(kids) > 1:
        raise InputError(
            f"{where}: a flexible link must carry at most one outboard joint, it carries {[model.names[c] for c in kids]}"
        )
    if kids:
        d, what = np.array(model.jointPlacements[kids[0]].translation), f"the offset of joint {model.names[kids[0]]!r}"
    elif model.existFrame(ee_frame) and model.frames[model.getFrameId(ee_frame)].parentJoint == j:
        d, what = (
            np.array(model.frames[model.getFrameId(ee_frame)].placement.translation),
            f"the offset of frame {ee_frame!r}",
        )
    else:
        raise InputError(
            f"{where}: the link has no outboard joint or end-effector frame, so its beam axis is undefined"
        )
    if not np.linalg.norm(d) > 0.0:
        raise InputError(f"{where}: {what} is zero, so the link has no length to be a beam")
    return j, d, what


def _parse(path: Path) -> ET.Element:
    try:
        return ET.parse(path).getroot()
    except ET.ParseError as exc:
        hint = f'; declare xmlns:flexpin="{NAMESPACE}" on <robot>' if "unbound prefix" in str(exc) else ""
        raise InputError(f"urdf: {path.name} is not well-formed XML: {exc}{hint}") from exc
    except OSError as exc:
        raise InputError(f"urdf: cannot read {path}: {exc.strerror or exc}") from exc


def _split(tag) -> tuple[str | None, str]:
    if isinstance(tag, str) and tag.startswith("{"):
        ns, _, local = tag[1:].partition("}")
        return ns, local
    return None, tag if isinstance(tag, str) else ""


def _tag_elements(root: ET.Element, file: str) -> dict[str, ET.Element]:
    """Link name → its beam element, after the structural checks (placement, count, namespace)."""
    out: dict[str, ET.Element] = {}
    for el in root.iter():
        ns, local = _split(el.tag)
        if ns != NAMESPACE:
            continue
        # the link that holds it (ElementTree keeps no parent pointers: search the links)
        holder = next((lk for lk in root.findall("link") if any(c is el for c in lk)), None)
        if holder is None:
            raise InputError(f"urdf: {file}: <flexpin:{local}> must be a direct child of a <link>")
        link = holder.get("name", "?")
        if local != "beam":
            close = difflib.get_close_matches(local, ["beam"], n=1)
            hint = " (did you mean <flexpin:beam>?)" if close else "; the only flexpin element is <flexpin:beam>"
            raise InputError(f"urdf: {file}, link {link!r}: unknown element <flexpin:{local}>{hint}")
        if link in out:
            raise InputError(f"urdf: {file}, link {link!r}: two <flexpin:beam> elements; a link carries at most one")
        out[link] = el
    for lk in root.findall("link"):
        for c in lk:
            ns, local = _split(c.tag)
            if local == "beam" and ns is not None and ns != NAMESPACE:
                raise InputError(
                    f"urdf: {file}, link {lk.get('name', '?')!r}: <beam> is in namespace {ns!r}; "
                    f'flexpin reads xmlns:flexpin="{NAMESPACE}"'
                )
    return out


def tagged_links(path) -> list[str]:
    """Names of the links of a URDF that carry a ``<flexpin:beam>`` element (no value checks).

    Parameters
    ----------
    path : str or Path
        URDF file.

    Returns
    -------
    list[str]
        In file order.
    """
    path = Path(path)
    return list(_tag_elements(_parse(path), path.name))


def _value(raw: str, key: str, where: str):
    """One attribute's value, typed and range-checked."""
    s = raw.strip()
    if key in ("n_bending", "n_stretch"):
        lo = 0 if key == "n_bending" else 1
        if not _INT_RE.match(s) or not lo <= int(s) <= 6:
            raise InputError(f"{where} {key}: must be an integer {lo}..6, got {raw!r}")
        return int(s)
    if key in _BOOLS:
        if s.lower() in _TRUE:
            return True
        if s.lower() in _FALSE:
            return False
        raise InputError(f"{where} {key}: must be a boolean (true, false, 1 or 0), got {raw!r}")
    try:
        v = float(s)
    except ValueError:
        raise InputError(f"{where} {key}: expected a number, got {raw!r}") from None
    if key == "damping_ratio":
        if not (math.isfinite(v) and 0.0 <= v < 1.0):
            raise InputError(f"{where} damping_ratio: must be in [0, 1), got {raw!r}")
    elif not (math.isfinite(v) and v > 0.0):
        raise InputError(f"{where} {key}: must be a finite number > 0, got {raw!r}")
    return v


def _beam(el: ET.Element, link: str, model: pin.Model, ee_frame: str, file: str) -> Beam:
    where = f"urdf: {file}, link {link!r}, <flexpin:beam>"
    kw = {}
    for key, raw in el.attrib.items():
        if key not in _ATTRIBUTES:
            close = difflib.get_close_matches(_split(key)[1], _ATTRIBUTES, n=1)
            hint = f"did you mean {close[0]!r}? " if close else ""
            raise InputError(f"{where}: unknown attribute {key!r}; {hint}attributes are {', '.join(_ATTRIBUTES)}")
        kw[key] = _value(raw, key, where)
    required = required_properties(kw.get("stretch", True), kw.get("torsion", True))
    for key in required:
        if key not in kw:
            raise InputError(
                f"{where} {key}: missing; a beam needs {', '.join(required)} "
                f'(EA unless stretch="false", rho_J and GJ unless torsion="false")'
            )
    _, d, what = beam_axis(model, link, ee_frame, f"urdf: {file}, link {link!r} (flexpin:beam)")
    Ld = float(np.linalg.norm(d))
    if "length" in kw and abs(kw["length"] - Ld) > 1e-6 * max(1.0, Ld):
        raise InputError(f"{where} length: {kw['length']!r} m disagrees with {what}, {Ld:.9g} m: drop it or fix it")
    kw["length"] = Ld
    try:
        return Beam(**kw)
    except InputError as exc:  # e.g. no mode selected
        raise InputError(f"{where}: {str(exc).replace('Beam.', '').replace('Beam: ', '')}") from exc


def read_beam_tags(path, model: pin.Model | None = None, ee_frame: str = "ee") -> dict[str, Beam]:
    """The flexible links a URDF declares with ``<flexpin:beam>`` elements.

    Parameters
    ----------
    path : str or Path
        URDF file.
    model : pinocchio.Model, optional
        Its rigid model (built from ``path`` when not given): the beam lengths come from it.
    ee_frame : str
        End-effector frame: the end of a beam on a link with no outboard joint.

    Returns
    -------
    dict[str, Beam]
        Link name → beam, in file order; empty for an untagged URDF.

    Raises
    ------
    InputError
        One line naming the file, the link and the attribute of a malformed element.
    """
    path = Path(path)
    elements = _tag_elements(_parse(path), path.name)
    if not elements:
        return {}
    if model is None:
        model = pin.buildModelFromUrdf(str(path))
    return {link: _beam(el, link, model, ee_frame, path.name) for link, el in elements.items()}
