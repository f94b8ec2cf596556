"""The SRMS preset (SPEC §2–§4), a planar two-link arm, their packaged URDFs, and arms rebuilt from
their descriptions."""

from __future__ import annotations

from dataclasses import fields, replace
from importlib.resources import files
from pathlib import Path

import numpy as np

from ..errors import InputError
from .arm import FlexibleArm
from .beam import Beam
from .fine_model import DEFAULT_QUADRATURE
from .payload import Payload
from .urdf_tags import read_beam_tags


def srms_urdf_path() -> Path:
    """Path of the packaged ``srms.urdf``.

    Returns
    -------
    Path
    """
    return Path(str(files("flexpin.model.urdf").joinpath("srms.urdf")))


def srms(
    payload: Payload | None = None, flexible: bool = True, n_quadrature: int = DEFAULT_QUADRATURE, **beam_overrides
) -> FlexibleArm:
    """The Shuttle arm of SPEC §2–§4: links 2–3 flexible with six modes each.

    The booms are the ``<flexpin:beam>`` elements of the packaged URDF (written by
    ``scripts/make_srms_urdf.py`` with the properties of :func:`~flexpin.model.beam.srms_beams`).

    Parameters
    ----------
    payload : Payload, optional
        Clamped at the end effector; ``Payload.paper()`` is the 15 t payload.
    flexible : bool
        False gives the rigid SRMS (no elastic coordinates).
    n_quadrature : int
        Gauss stations per boom.
    **beam_overrides
        Beam fields applied to both booms (``damping_ratio=0.01``, ``stretch=False`` …).

    Returns
    -------
    FlexibleArm
    """
    unknown = sorted(set(beam_overrides) - {f.name for f in fields(Beam)})
    if unknown:
        raise InputError(f"srms: unknown Beam field(s) {unknown}; fields are {[f.name for f in fields(Beam)]}")
    if not flexible:
        beams = False
    elif beam_overrides:
        beams = {k: replace(b, **beam_overrides) for k, b in read_beam_tags(srms_urdf_path()).items()}
    else:
        beams = None  # the tags as they are
    arm = FlexibleArm.from_urdf(srms_urdf_path(), "ee", beams, payload, n_quadrature)
    arm._preset = "srms"
    return arm


def planar_two_link(payload: Payload | None = None, **beam_overrides) -> FlexibleArm:
    """A planar two-link arm with both links flexible: the SRMS's two booms on two pitch joints
    about z (the packaged ``planar2.urdf``), the end effector at the second boom's tip.

    Parameters
    ----------
    payload : Payload, optional
        Clamped at the end effector.
    **beam_overrides
        Beam fields applied to both booms (``n_bending=4``, ``stretch=False`` …).

    Returns
    -------
    FlexibleArm
    """
    unknown = sorted(set(beam_overrides) - {f.name for f in fields(Beam)})
    if unknown:
        raise InputError(
            f"planar_two_link: unknown Beam field(s) {unknown}; fields are {[f.name for f in fields(Beam)]}"
        )
    path = Path(str(files("flexpin.model.urdf").joinpath("planar2.urdf")))
    beams = {k: replace(b, **beam_overrides) for k, b in read_beam_tags(path).items()} if beam_overrides else None
    return FlexibleArm.from_urdf(path, "ee", beams, payload)


def arm_from_description(d: dict) -> FlexibleArm:
    """Rebuild an arm from :meth:`FlexibleArm.describe` output (e.g. a result file's metadata).

    Parameters
    ----------
    d : dict
        The description: ``preset`` or ``urdf``, ``ee_frame``, ``flexible``, ``payload``, ``n_quadrature``,
        ``gravity`` (zero when absent, as in descriptions written before it existed).

    Returns
    -------
    FlexibleArm
    """
    try:
        pl = d.get("payload")
        payload = (
            None
            if pl is None
            else Payload(
                pl["mass"], np.array(pl["first_moment"]), np.array(pl["inertia"]), pl.get("length"), pl.get("radius")
            )
        )
        flexible = {k: Beam(**v) for k, v in d.get("flexible", {}).items()}
        path = srms_urdf_path() if d.get("preset") == "srms" else d["urdf"]
        # the description lists every flexible link: the file's tags are not read
        arm = FlexibleArm.from_urdf(
            path,
            d.get("ee_frame", "ee"),
            flexible,
            payload,
            int(d.get("n_quadrature", DEFAULT_QUADRATURE)),
            tags=False,
            gravity=d.get("gravity"),
        )
    except (KeyError, TypeError) as exc:
        raise InputError(f"arm description: missing or malformed field ({exc})") from exc
    if d.get("preset") == "srms":
        arm._preset = "srms"
    return arm
