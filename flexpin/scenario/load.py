"""Scenario files → :class:`~flexpin.scenario.schema.Scenario`: TOML tables merged over the defaults,
every key checked, one-line errors naming the field."""

from __future__ import annotations

from dataclasses import asdict, fields, replace
from importlib.resources import files
from pathlib import Path
from typing import Any, Mapping

import numpy as np

try:
    import tomllib
except ImportError:  # Python 3.10: the same parser from PyPI (a dependency there)
    import tomli as tomllib

from ..errors import InputError
from ..model.beam import Beam, required_properties, srms_beams
from ..model.urdf_tags import read_beam_tags, tagged_links
from . import validate as V
from .urdf_file import _parse_urdf
from .schema import (
    _BEAM_FIELDS,
    CONTROLLERS,
    OUTPUT_FILES,
    PRESETS,
    TRAJECTORIES,
    DRIVES,
    ControllerSpec,
    IntegratorSpec,
    OutputSpec,
    PayloadSpec,
    RobotSpec,
    Scenario,
    TrajectorySpec,
    _check_name,
    _tuplify,
)

# ============================================================================ dict/TOML → Scenario
_TOP_KEYS = (
    "name",
    "description",
    "t_final",
    "robot",
    "payload",
    "trajectory",
    "controller",
    "integrator",
    "output",
    "cases",
)
_ROBOT_KEYS = ("preset", "urdf", "ee_frame", "rigid", "flexible", "n_quadrature", "gravity")
_PAYLOAD_KEYS = ("mass", "first_moment", "inertia", "length", "radius")
_TRAJ_KEYS = tuple(f.name for f in fields(TrajectorySpec))
_CTRL_KEYS = tuple(f.name for f in fields(ControllerSpec))
_INTEG_KEYS = tuple(f.name for f in fields(IntegratorSpec))
_OUT_KEYS = tuple(f.name for f in fields(OutputSpec))


def _table(d: Mapping, key: str, where: str) -> dict:
    v = d.get(key, {})
    if not isinstance(v, Mapping):
        raise InputError(f"{where}: expected a table ([{where}]), got {v!r}")
    return dict(v)


def _merge(base: dict, over: Mapping, where: str = "") -> dict:
    """Deep merge: tables merge key by key, everything else is replaced.

    One rule keeps payloads physical: a ``payload`` override giving ``mass`` alone over a base
    payload given in full (mass, first_moment, inertia) scales that base payload linearly to the
    new mass (c_t, J_t ∝ m_t), as ``mass`` alone scales the paper's payload.
    """
    if where == "payload":
        over = _scaled_payload_override(base, over)
    out = dict(base)
    for k, v in over.items():
        sub = f"{where}.{k}" if where else k
        if isinstance(v, Mapping) and isinstance(out.get(k), Mapping):
            out[k] = _merge(dict(out[k]), v, sub)
        else:
            out[k] = v
    return out


def _scaled_payload_override(base: Mapping, over: Mapping) -> Mapping:
    full = ("mass", "first_moment", "inertia")
    if "mass" not in over or "first_moment" in over or "inertia" in over or not all(k in base for k in full):
        return over
    try:
        s = float(over["mass"]) / float(base["mass"])
        c = (np.asarray(base["first_moment"], dtype=float) * s).tolist()
        J = (np.asarray(base["inertia"], dtype=float) * s).tolist()
    except (TypeError, ValueError, ZeroDivisionError, OverflowError):
        return over  # let validation name the bad field
    if not (np.isfinite(s) and s > 0):
        return over
    return {**dict(over), "first_moment": c, "inertia": J}


def _robot(d: dict, base_dir: Path) -> RobotSpec:
    V.check_keys(d, _ROBOT_KEYS, "robot")
    kw: dict[str, Any] = {}
    if "urdf" in d:
        u = V.string(d["urdf"], "robot.urdf")
        p = Path(u).expanduser()
        kw["urdf"] = str(p if p.is_absolute() else (base_dir / p))
        kw["preset"] = None
        if "preset" in d:
            raise InputError("robot.urdf: give either robot.preset or robot.urdf, not both")
    elif "preset" in d:
        kw["preset"] = V.string(d["preset"], "robot.preset", PRESETS)
    for k, conv in (("ee_frame", V.string), ("rigid", V.boolean)):
        if k in d:
            kw[k] = conv(d[k], f"robot.{k}")
    if "n_quadrature" in d:
        kw["n_quadrature"] = V.integer(d["n_quadrature"], "robot.n_quadrature", 2, 64)
    if "gravity" in d:
        kw["gravity"] = _gravity(d["gravity"])
    flex = _table(d, "flexible", "robot.flexible") if "flexible" in d else None
    if kw.get("preset", "srms") == "srms":
        base_beams = srms_beams()
    elif flex and Path(kw["urdf"]).is_file():
        # a table over a <flexpin:beam> link overrides some of its properties (RobotSpec.build
        # adds the other tagged links): read them now (ElementTree; Pinocchio only for a tagged file)
        try:
            base_beams = {}
            if tagged_links(kw["urdf"]):
                base_beams = read_beam_tags(kw["urdf"], _parse_urdf(kw["urdf"], "robot.urdf"), kw.get("ee_frame", "ee"))
        except InputError as exc:
            msg = str(exc)
            raise InputError(V.one_line("robot." + msg if msg.startswith("urdf:") else msg)) from exc
    else:
        base_beams = {}
    # the preset's booms are all listed; a URDF's tagged links only where the file overrides them
    beams = dict(base_beams) if kw.get("preset", "srms") == "srms" else {}
    if flex is not None:
        for link, bd in flex.items():
            where = f"robot.flexible.{link}"
            if not isinstance(bd, Mapping):
                raise InputError(f"{where}: expected a table of beam properties ({', '.join(_BEAM_FIELDS)})")
            beams[link] = _beam(dict(bd), base_beams.get(link), where)
    return RobotSpec(flexible=tuple(beams.items()), **kw)


def _gravity(x) -> tuple:
    """``[robot] gravity``: three numbers, m/s² in the base frame."""
    return V.vec(x, 3, "robot.gravity")


def _beam(d: dict, base: Beam | None, where: str) -> Beam:
    V.check_keys(d, _BEAM_FIELDS, where)
    kw = asdict(base) if base is not None else {}
    for k, v in d.items():
        if k in ("n_bending", "n_stretch"):
            kw[k] = V.integer(v, f"{where}.{k}", 0 if k == "n_bending" else 1, 6)
        elif k in ("stretch", "torsion", "geometric_stiffening"):
            kw[k] = V.boolean(v, f"{where}.{k}")
        elif k == "damping_ratio":
            kw[k] = V.in_range(v, f"{where}.{k}", 0.0, 1.0)
        else:
            unit = {
                "length": "m",
                "rho_A": "kg/m",
                "EI_y": "N m^2",
                "EI_z": "N m^2",
                "EA": "N",
                "rho_J": "kg m",
                "GJ": "N m^2",
            }[k]
            kw[k] = V.positive(v, f"{where}.{k}", unit)
    required = ["length"] + required_properties(kw.get("stretch", True), kw.get("torsion", True))
    for k in required:
        if k not in kw:
            raise InputError(
                f"{where}.{k}: missing; a flexible link needs {', '.join(required)} "
                f"(EA with stretch = true, rho_J and GJ with torsion = true)"
            )
    try:
        return Beam(**kw)
    except InputError as exc:
        msg = str(exc)
        raise InputError(
            V.one_line(msg.replace("Beam.", f"{where}.", 1) if msg.startswith("Beam") else f"{where}: {msg}")
        ) from exc


def _payload(d: dict) -> PayloadSpec:
    V.check_keys(d, _PAYLOAD_KEYS, "payload")
    draw = {k: V.positive(d[k], f"payload.{k}", "m") for k in ("length", "radius") if k in d}
    if "mass" in d:
        V.positive(d["mass"], "payload.mass", "kg")
    given = [k for k in ("mass", "first_moment", "inertia") if k in d]
    if not given:
        return PayloadSpec(**draw) if draw else PayloadSpec()
    if given == ["mass"]:
        return (
            PayloadSpec.scaled_paper(float(d["mass"]), **draw) if draw else PayloadSpec.scaled_paper(float(d["mass"]))
        )
    missing = [k for k in ("mass", "first_moment", "inertia") if k not in d]
    if missing:
        raise InputError(
            f"payload.{missing[0]}: missing: give mass, first_moment and inertia together "
            f"(or mass alone for the paper's payload scaled linearly)"
        )
    return PayloadSpec(
        float(d["mass"]),
        V.vec(d["first_moment"], 3, "payload.first_moment"),
        V.mat(d["inertia"], 3, "payload.inertia"),
        **draw,
    )


def _trajectory(d: dict) -> TrajectorySpec:
    V.check_keys(d, _TRAJ_KEYS, "trajectory")
    kw: dict[str, Any] = {}
    if "kind" in d:
        kw["kind"] = V.string(d["kind"], "trajectory.kind", TRAJECTORIES)
    if "drive" in d:
        kw["drive"] = V.string(d["drive"], "trajectory.drive", DRIVES)
    for k in ("theta_start", "theta_final"):
        if k in d:
            v = d[k]
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                kw[k] = V.number(v, f"trajectory.{k}")  # one angle for every joint (see build())
            elif isinstance(v, list):
                kw[k] = tuple(V.number(x, f"trajectory.{k}[{i}]") for i, x in enumerate(v))
            else:
                raise InputError(f"trajectory.{k}: expected a list of joint angles (rad) or one number, got {v!r}")
    if "T" in d:
        kw["T"] = V.positive(d["T"], "trajectory.T", "s")
    if "waypoints" in d:
        w = d["waypoints"]
        if not isinstance(w, list) or not all(isinstance(r, list) for r in w):
            raise InputError(
                "trajectory.waypoints: expected a list of joint-angle lists, e.g. [[0.1, 0.2, ...], [...]]"
            )
        kw["waypoints"] = tuple(
            tuple(V.number(x, f"trajectory.waypoints[{i}][{j}]") for j, x in enumerate(r)) for i, r in enumerate(w)
        )
    if "durations" in d:
        ds = d["durations"]
        if not isinstance(ds, list):
            raise InputError(f"trajectory.durations: expected a list of segment durations (s), got {ds!r}")
        kw["durations"] = tuple(V.positive(x, f"trajectory.durations[{i}]", "s") for i, x in enumerate(ds))
    if kw.get("kind", "cycloid") == "waypoints":
        for k, why in (("T", "give durations per waypoint"), ("theta_final", "the last waypoint is the end")):
            if k in kw:
                raise InputError(f"trajectory.{k}: not used with kind = 'waypoints' ({why})")
    return TrajectorySpec(**kw)


def _controller(d: dict) -> ControllerSpec:
    V.check_keys(d, _CTRL_KEYS, "controller")
    kw = dict(d)
    if "kind" in kw:
        V.string(kw["kind"], "controller.kind", CONTROLLERS)
    for k in ("Omega_c", "mu", "design_payload_mass"):
        if k in kw:
            kw[k] = V.number(kw[k], f"controller.{k}")
    for k in ("Lambda", "K_d", "Gamma", "a_hat0"):
        if k in kw:
            kw[k] = _tuplify(kw[k])
    return ControllerSpec(**kw)


def _integrator(d: dict) -> IntegratorSpec:
    V.check_keys(d, _INTEG_KEYS, "integrator")
    return IntegratorSpec(**{k: V.number(v, f"integrator.{k}") for k, v in d.items()})


def _output(d: dict) -> OutputSpec:
    V.check_keys(d, _OUT_KEYS, "output")
    kw = dict(d)
    if "dir" in kw:
        kw["dir"] = V.string(kw["dir"], "output.dir")
    if "files" in kw:
        if not isinstance(kw["files"], list):
            raise InputError(f"output.files: expected a list drawn from {list(OUTPUT_FILES)}, got {kw['files']!r}")
        kw["files"] = tuple(kw["files"])
    return OutputSpec(**kw)


def _prescribed(d: Mapping) -> bool:
    tr = d.get("trajectory")
    return isinstance(tr, Mapping) and tr.get("drive") == "prescribed"


def _no_controller(d: Mapping) -> None:
    """A [controller] table beside ``trajectory.drive = "prescribed"`` is a contradiction."""
    if _prescribed(d) and "controller" in d:
        raise InputError(
            "controller: not used with trajectory.drive = 'prescribed' (the joints follow the path "
            "exactly and the run records the torques it needs): remove the [controller] table "
            "(or --controller), or set trajectory.drive = 'controller'"
        )


def _single(d: dict, base_dir: Path, source: str | None, default_name: str) -> Scenario:
    kw: dict[str, Any] = {"name": _check_name(d.get("name", default_name), "name"), "source": source}
    if "description" in d:
        kw["description"] = V.string(d["description"], "description")
    if "t_final" in d:
        kw["t_final"] = V.positive(d["t_final"], "t_final", "s")
    for key, fn in (
        ("payload", _payload),
        ("trajectory", _trajectory),
        ("controller", _controller),
        ("integrator", _integrator),
        ("output", _output),
    ):
        if key in d:
            kw[key] = fn(_table(d, key, key))
    if "robot" in d:
        kw["robot"] = _robot(_table(d, "robot", "robot"), base_dir)
    return Scenario(**kw)


def scenario_from_dict(d: Mapping, base_dir=None, source: str | None = None) -> Scenario:
    """Build and validate a :class:`Scenario` from a TOML-shaped dict.

    Parameters
    ----------
    d : mapping
        The parsed TOML (see the module docstring for its tables).
    base_dir : path, optional
        Folder against which a relative ``robot.urdf`` is resolved (the scenario file's folder;
        the working folder by default).
    source : str, optional
        Recorded as :attr:`Scenario.source`.

    Raises
    ------
    InputError
        The first problem found, as a one-line message naming the field.
    """
    if not isinstance(d, Mapping):
        raise InputError(f"scenario: expected a table of settings, got {type(d).__name__}")
    base_dir = Path.cwd() if base_dir is None else Path(base_dir)
    d = dict(d)
    if "sweep" in d:
        raise InputError("sweep: a [sweep] table is run by `flexpin sweep SCENARIO.toml --out DIR` (flexpin.sweep)")
    V.check_keys(d, _TOP_KEYS, "")
    V.check_finite(d)
    default_name = Path(source).stem if source else "scenario"
    cases_raw = d.pop("cases", None)
    _no_controller(d)
    base = _single(d, base_dir, source, default_name)
    if cases_raw is None:
        return base
    if not isinstance(cases_raw, list) or not cases_raw or not all(isinstance(c, Mapping) for c in cases_raw):
        raise InputError("cases: expected one or more [[cases]] tables")
    cases = []
    for i, c in enumerate(cases_raw):
        c = dict(c)
        V.check_keys(c, [k for k in _TOP_KEYS if k != "cases"], f"cases[{i}]")
        if "name" not in c:
            raise InputError(f"cases[{i}].name: missing: every case needs a name (its file stem)")
        try:
            _no_controller(_merge({"trajectory": d.get("trajectory", {})}, c) if "controller" in c else {})
            merged = _merge(d, c)
            if _prescribed(merged):  # a prescribed case of a sweep: the base's [controller] is not its
                merged.pop("controller", None)
            if "output" in merged and "name" in merged["output"] and "name" not in c.get("output", {}):
                merged["output"] = {k: v for k, v in merged["output"].items() if k != "name"}
            cases.append(_single(merged, base_dir, source, default_name))
        except InputError as exc:
            raise InputError(f"cases[{i}].{exc}") from exc
    return replace(base, cases=tuple(cases))


def packaged_scenarios() -> list[str]:
    """Names of the scenario files shipped with flexpin (``flexpin run paper`` finds them)."""
    return sorted(p.name[:-5] for p in files("flexpin.scenario.packaged").iterdir() if p.name.endswith(".toml"))


def _find(path) -> Path:
    p = Path(path).expanduser()
    if p.is_file():
        return p
    name = p.name[:-5] if p.name.endswith(".toml") else p.name
    if p.parent == Path(".") and name in packaged_scenarios():
        return Path(str(files("flexpin.scenario.packaged").joinpath(f"{name}.toml")))
    if p.is_dir():
        raise InputError(f"scenario: {p} is a folder, not a scenario file")
    raise InputError(f"scenario: file not found: {p} (packaged scenarios: {', '.join(packaged_scenarios())})")


def read_scenario_dict(path) -> tuple[dict, Path]:
    """Parse a scenario file (or a packaged scenario's name) into a dict; returns (dict, file)."""
    p = _find(path)
    try:
        text = p.read_bytes().decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(f"scenario: {p} is not UTF-8 text: {exc}") from exc
    except OSError as exc:
        raise InputError(f"scenario: cannot read {p}: {exc.strerror or exc}") from exc
    try:
        return tomllib.loads(text), p
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"scenario: {p.name} is not valid TOML: {V.one_line(exc)}") from exc


def load_scenario(path, overrides: Mapping | None = None) -> Scenario:
    """Load and validate a scenario file.

    Parameters
    ----------
    path : str or Path
        A TOML file, or the name of a packaged scenario (``"paper"``, ``"payload-sweep"``).
    overrides : mapping, optional
        A TOML-shaped dict merged over the file (tables key by key), e.g.
        ``{"t_final": 2.0, "controller": {"kind": "pd"}}``.

    Returns
    -------
    Scenario

    Raises
    ------
    InputError
        Missing file, malformed TOML, unknown key (with a suggestion), a value out of range.
        Checks that need the robot model (URDF, link and frame names, vector lengths,
        singular paths) are done by :func:`check_scenario`.
    """
    d, p = read_scenario_dict(path)
    if overrides:
        d = _merge(d, overrides)
        if d.get("cases") and overrides:
            top = {k: v for k, v in overrides.items() if k != "cases"}
            d["cases"] = [_merge(c, top) if isinstance(c, Mapping) else c for c in d["cases"]]
    return scenario_from_dict(d, base_dir=p.parent, source=str(p))
