"""Visual geometry of any URDF for :mod:`flexpin.viz`: ``package://`` mesh URIs resolved the way
Pinocchio and example-robot-data do, and a stand-in shape for a mesh that cannot be found.

:func:`build_visual_model` reads the URDF's XML, resolves every ``<mesh filename=...>`` to an
absolute file (see :func:`package_dirs` for where ``package://NAME/...`` is looked for), replaces
each visual whose mesh is still missing by a cylinder from the link origin to its first child
joint (a 5 cm box when the link has no child), warns once per missing file, and hands the edited
XML to ``pinocchio.buildGeomFromUrdfString``.
"""

from __future__ import annotations

import os
import warnings
import xml.etree.ElementTree as ET
from pathlib import Path
from urllib.parse import unquote, urlparse

import numpy as np

from ..errors import InputError

__all__ = [
    "collision_lib",
    "package_dirs",
    "resolve_uri",
    "resolved_urdf_xml",
    "build_visual_model",
    "meshcat_object",
    "set_visual",
    "MissingMeshWarning",
]


class MissingMeshWarning(UserWarning):
    """A URDF mesh could not be found; the link is drawn as a plain shape instead."""


def _erd_dirs() -> list[Path]:
    """example-robot-data's model folder (``.../share/example-robot-data/robots``) and its parents."""
    try:
        import example_robot_data
    except ImportError:
        return []
    try:
        robots = Path(example_robot_data.getModelPath("")).resolve()
    except OSError:
        return []
    return [robots, robots.parent, robots.parent.parent]


def package_dirs(urdf_path) -> list[Path]:
    """Folders in which ``package://NAME/rest`` is looked up as ``DIR/NAME/rest`` (or ``DIR/rest``
    when ``DIR`` is itself named ``NAME``), in this order.

    Parameters
    ----------
    urdf_path : str or Path
        The URDF file; its own folder and every parent of it are searched first.

    Returns
    -------
    list[Path]
        The URDF's folder and its parents, then ``ROS_PACKAGE_PATH`` entries, then
        example-robot-data's model folder (``example_robot_data.getModelPath``) and its parents;
        duplicates removed.
    """
    here = Path(urdf_path).resolve().parent
    dirs = [here, *here.parents]
    dirs += [Path(p) for p in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep) if p]
    dirs += _erd_dirs()
    out, seen = [], set()
    for d in dirs:
        if d not in seen:
            seen.add(d)
            out.append(d)
    return out


def resolve_uri(uri: str, urdf_path, dirs: list[Path] | None = None) -> Path | None:
    """The file a URDF mesh ``filename`` names, or None when it cannot be found.

    Parameters
    ----------
    uri : str
        ``package://NAME/rest``, ``file:///abs/path``, an absolute path or a path relative to the URDF.
    urdf_path : str or Path
        The URDF file.
    dirs : list[Path], optional
        Package folders (default :func:`package_dirs`).

    Returns
    -------
    Path or None
    """
    if uri.startswith("package://"):
        rest = uri[len("package://") :]
        name, _, sub = rest.partition("/")
        for d in package_dirs(urdf_path) if dirs is None else dirs:
            for cand in (d / name / sub, d / sub if d.name == name else None):
                if cand is not None and cand.is_file():
                    return cand.resolve()
        return None
    if uri.startswith("file://"):
        p = Path(unquote(urlparse(uri).path))
    else:
        p = Path(uri)
        if not p.is_absolute():
            p = Path(urdf_path).resolve().parent / p
    return p.resolve() if p.is_file() else None


def _xyz(elem, key: str) -> np.ndarray:
    if elem is None or elem.get(key) is None:
        return np.zeros(3)
    return np.array([float(v) for v in elem.get(key).split()])


def _stand_in(root: ET.Element, link: str) -> ET.Element:
    """``<visual>`` content for a link without its mesh: a cylinder to its first child joint."""
    child = None
    for j in root.iter("joint"):
        parent = j.find("parent")
        if parent is not None and parent.get("link") == link:
            child = _xyz(j.find("origin"), "xyz")
            break
    vis = ET.Element("visual")
    n = 0.0 if child is None else float(np.linalg.norm(child))
    if n < 1e-3:
        ET.SubElement(vis, "origin", xyz="0 0 0", rpy="0 0 0")
        g = ET.SubElement(vis, "geometry")
        ET.SubElement(g, "box", size="0.05 0.05 0.05")
        return vis
    z = child / n
    # rotation taking +z to the child direction (URDF rpy = fixed-axis roll, pitch, yaw)
    pitch = float(np.arctan2(np.hypot(z[0], z[1]), z[2]))
    yaw = float(np.arctan2(z[1], z[0]))
    mid = 0.5 * child
    ET.SubElement(vis, "origin", xyz=" ".join(f"{v:.9g}" for v in mid), rpy=f"0 {pitch:.9g} {yaw:.9g}")
    g = ET.SubElement(vis, "geometry")
    ET.SubElement(g, "cylinder", radius=f"{max(0.01, 0.08 * n):.6g}", length=f"{n:.9g}")
    return vis


def resolved_urdf_xml(urdf_path) -> tuple[str, list[str]]:
    """The URDF's XML with every visual mesh made an absolute path, and missing ones replaced.

    Parameters
    ----------
    urdf_path : str or Path

    Returns
    -------
    xml : str
        The edited URDF.
    missing : list[str]
        The mesh URIs that could not be found (each once, in order).
    """
    try:
        tree = ET.parse(str(urdf_path))
    except (OSError, ET.ParseError) as exc:
        raise InputError(f"arm.urdf_path: cannot read {urdf_path}: {exc}") from exc
    root = tree.getroot()
    dirs = package_dirs(urdf_path)
    missing: list[str] = []
    for link in root.iter("link"):
        for vis in list(link.findall("visual")):
            mesh = vis.find("geometry/mesh")
            if mesh is None:
                continue
            uri = mesh.get("filename", "")
            path = resolve_uri(uri, urdf_path, dirs)
            if path is not None:
                mesh.set("filename", str(path))
                continue
            if uri not in missing:
                missing.append(uri)
            stand = _stand_in(root, link.get("name"))
            mat = vis.find("material")
            if mat is not None:
                stand.append(mat)
            at = list(link).index(vis)
            link.remove(vis)
            link.insert(at, stand)
    return ET.tostring(root, encoding="unicode"), missing


def collision_lib():
    """Pinocchio's geometry library: ``coal`` (Pinocchio 3.4+ / 4) or ``hppfcl`` (older)."""
    try:
        import coal
    except ImportError:  # pragma: no cover - older Pinocchio wheels
        import hppfcl as coal
    return coal


def build_visual_model(model, urdf_path):
    """Pinocchio's VISUAL ``GeometryModel`` of a URDF, with ``package://`` meshes resolved.

    Parameters
    ----------
    model : pinocchio.Model
        The URDF's kinematic model.
    urdf_path : str or Path

    Returns
    -------
    pinocchio.GeometryModel

    Warns
    -----
    MissingMeshWarning
        Once per mesh file that cannot be found (that visual becomes a cylinder or box).

    Raises
    ------
    InputError
        The URDF cannot be read or parsed.
    """
    import pinocchio as pin

    xml, missing = resolved_urdf_xml(urdf_path)
    for uri in missing:
        warnings.warn(
            f"flexpin.viz: mesh {uri} (in {urdf_path}) could not be found in the package folders "
            "(the URDF's folder and its parents, ROS_PACKAGE_PATH, example-robot-data); that link is "
            "drawn as a plain cylinder/box",
            MissingMeshWarning,
            stacklevel=3,
        )
    try:
        return pin.buildGeomFromUrdfString(model, xml, pin.GeometryType.VISUAL)
    except Exception as exc:  # parser errors
        raise InputError(f"arm.urdf_path: cannot read visuals from {urdf_path}: {exc}") from exc


def meshcat_object(geom_obj):
    """meshcat geometry of one Pinocchio visual: primitives here, mesh files through Pinocchio.

    Primitives (box, cylinder, sphere, cone; a capsule as its cylinder) are built directly, as
    ``pinocchio.visualize.MeshcatVisualizer.loadPrimitive`` does (three.js cylinders lie along
    y: turned onto coal's z axis); mesh files go to its ``loadMeshFromFile`` — imported only then,
    since ``pinocchio.visualize`` costs about a second to import (trimesh, scipy).

    Parameters
    ----------
    geom_obj : pinocchio.GeometryObject

    Returns
    -------
    meshcat geometry or None
        None for a geometry meshcat cannot show (with Pinocchio's warning).
    """
    import meshcat.geometry as mg

    coal = collision_lib()
    g = geom_obj.geometry
    if isinstance(g, coal.ShapeBase) and not isinstance(g, coal.ConvexBase):
        R = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
        rotated = type("RotatedCylinder", (mg.Cylinder,), {"intrinsic_transform": lambda self: R})
        if isinstance(g, (coal.Cylinder, coal.Capsule)):
            return rotated(2.0 * g.halfLength, g.radius)
        if isinstance(g, coal.Cone):
            return rotated(2.0 * g.halfLength, 0, g.radius, 0)
        if isinstance(g, coal.Box):
            return mg.Box(tuple(float(v) for v in 2.0 * g.halfSide))
        if isinstance(g, coal.Sphere):
            return mg.Sphere(g.radius)
    from pinocchio.visualize import MeshcatVisualizer

    loader = MeshcatVisualizer()
    if isinstance(g, coal.ShapeBase):
        return loader.loadPrimitive(geom_obj)
    return loader.loadMeshFromFile(geom_obj)


def set_visual(node, obj, material, override: bool = False) -> None:
    """Put a visual's geometry at a meshcat node.

    A Collada mesh (Pinocchio's ``DaeMeshGeometry``) is a whole object with its own materials
    and is sent as it is (``material`` replaces them only when ``override``); anything else goes
    through ``node.set_object(obj, material)``.

    Parameters
    ----------
    node : meshcat.Visualizer
        The node (``vis[path]``).
    obj : meshcat geometry
        From :func:`meshcat_object`.
    material : meshcat.geometry.Material
    override : bool
        Use ``material`` on a Collada mesh too (e.g. to make it transparent).
    """
    if hasattr(obj, "dae_raw"):
        obj.path = node.path
        if override:
            obj.material = material
        node.window.send(obj)
    else:
        node.set_object(obj, material)
