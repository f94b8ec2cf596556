"""Scenario files: a whole run described in TOML, loaded into typed frozen dataclasses.

Defaults live in code (the paper's run: SRMS with flexible booms, the 15 t payload, the 0.4 rad
cycloid in 20 s, the adaptive μ-tip controller with the paper's gains, 30 s); a file overrides
only what it names.  A minimal file::

    name = "paper-pd"
    [controller]
    kind = "pd"

Tables and keys (every key optional)::

    name, description, t_final                    # top level (t_final in s, default 30)
    [robot]       preset = "srms" | urdf = "arm.urdf" (relative to the file), ee_frame, rigid,
                  n_quadrature, [robot.flexible.<link>] length rho_A EI_y EI_z EA rho_J GJ
                  n_bending stretch torsion damping_ratio   (SRMS: overrides of its booms)
    [payload]     mass (alone: the paper's payload scaled linearly), first_moment, inertia
                  (3x3, or its diagonal; about the end-effector origin), length, radius
    [trajectory]  kind = "cycloid": theta_start, theta_final (list, or one number for all), T
                  kind = "waypoints": theta_start, waypoints = [[...], ...], durations = [...]
    [controller]  kind = "pd" | "fixed" | "adaptive", Omega_c, mu, Lambda, K_d, Gamma, a_hat0,
                  design_payload_mass (design K_d, Γ for this mass instead of the true payload)
    [integrator]  rtol, dt_out
    [output]      dir (relative to the working folder), name, files = ["npz", "csv"]
    [[cases]]     a sweep: each case has a name and overrides any of the above (payload.mass
                  alone scales the base payload linearly)

Python API: :func:`load_scenario`, :func:`check_scenario`, :func:`run`; command line: ``flexpin run``
and ``flexpin check`` (:func:`add_cli`).  Bad input raises :class:`~flexpin.errors.InputError`
with a one-line message naming the field, before anything is simulated or written.
"""
from __future__ import annotations

import argparse
import difflib
import importlib
import importlib.util
import re
import sys
import time
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Mapping

import numpy as np

try:
    import tomllib
except ImportError:  # Python 3.10: the same parser from PyPI (a dependency there)
    import tomli as tomllib

from . import validate as V
from .errors import FlexpinError, InputError, SimulationDiverged
from .modes import Beam, srms_beams
from .payload import Payload
from .results import SIGNAL_EXIT, Interrupted, deferred_interrupts, interrupt_on_signals, save_result

CONTROLLERS = ("pd", "fixed", "adaptive")
TRAJECTORIES = ("cycloid", "waypoints")
PRESETS = ("srms",)
OUTPUT_FILES = ("npz", "csv")
_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")
_BEAM_FIELDS = tuple(f.name for f in fields(Beam))
_BEAM_REQUIRED = ("length", "rho_A", "EI_y", "EI_z")


def _check_name(x: Any, field_: str) -> str:
    s = V.string(x, field_)
    if not _NAME_RE.match(s):
        raise InputError(f"{field_}: {s!r} is not a usable file name: use letters, digits, '.', '_' and '-' "
                         f"(starting with a letter or digit)")
    return s


def _tuplify(x):
    if isinstance(x, np.ndarray):
        x = x.tolist()
    if isinstance(x, (list, tuple)):
        return tuple(_tuplify(v) for v in x)
    return x


# ============================================================================ the typed scenario
@dataclass(frozen=True)
class RobotSpec:
    """The arm: the SRMS preset or a URDF, its flexible links and end-effector frame.

    Attributes
    ----------
    preset : "srms" or None
        The packaged Shuttle arm (SPEC §2–§4); None when ``urdf`` is given.
    urdf : str or None
        URDF file (absolute after loading a scenario file).
    ee_frame : str
        Frame F_{N+1} where ρ is measured and the payload is clamped.
    rigid : bool
        True ignores ``flexible`` (a rigid arm).
    flexible : tuple of (link name, Beam)
        Flexible links; the SRMS preset's two booms by default.
    n_quadrature : int
        Gauss stations per flexible link.
    """

    preset: str | None = "srms"
    urdf: str | None = None
    ee_frame: str = "ee"
    rigid: bool = False
    flexible: tuple = field(default_factory=lambda: tuple(srms_beams().items()))
    n_quadrature: int = 8

    def __post_init__(self):
        if self.preset is not None:
            V.string(self.preset, "robot.preset", PRESETS)
            if self.urdf is not None:
                raise InputError("robot.urdf: give either robot.preset or robot.urdf, not both")
        elif self.urdf is None:
            raise InputError("robot: give robot.preset = 'srms' or robot.urdf = 'path/to/arm.urdf'")
        V.string(self.ee_frame, "robot.ee_frame")
        V.boolean(self.rigid, "robot.rigid")
        V.integer(self.n_quadrature, "robot.n_quadrature", 2, 64)
        for name, beam in self.flexible:
            if not isinstance(beam, Beam):
                raise InputError(f"robot.flexible.{name}: expected a flexpin.Beam")

    @property
    def beams(self) -> dict[str, Beam]:
        """Flexible links as a dict (empty for a rigid arm)."""
        return {} if self.rigid else dict(self.flexible)

    def build(self, payload: Payload | None):
        """The :class:`~flexpin.arm.FlexibleArm` (parses the URDF; URDF and name errors named)."""
        from .arm import FlexibleArm, srms_urdf_path

        path = str(srms_urdf_path()) if self.preset == "srms" else self.urdf
        model = _parse_urdf(path, "robot.urdf")
        _check_names(model, self, path)
        try:
            arm = FlexibleArm(model, self.ee_frame, self.beams, payload, self.n_quadrature, urdf_path=path)
        except InputError as exc:
            msg = str(exc)
            for a, b in (("flexible[", "robot.flexible["), ("ee_frame:", "robot.ee_frame:"),
                         ("n_quadrature:", "robot.n_quadrature:"), ("model:", "robot.urdf:")):
                if msg.startswith(a):
                    msg = b + msg[len(a):]
            raise InputError(V.one_line(msg)) from exc
        if self.preset == "srms":
            arm._preset = "srms"  # describe() then names the packaged URDF
        return arm


@dataclass(frozen=True)
class PayloadSpec:
    """The payload's mass properties relative to the end-effector frame origin (SPEC §3).

    The default is the paper's 15 t payload; :meth:`scaled_paper` gives the paper's payload
    with c_t and J_t scaled linearly to another mass (the paper's sweep).
    """

    mass: float = 15000.0
    first_moment: tuple = (75000.0, 0.0, 0.0)
    inertia: tuple = ((30e3, 0.0, 0.0), (0.0, 515e3, 0.0), (0.0, 0.0, 515e3))
    length: float | None = 10.0
    radius: float | None = 2.0

    def __post_init__(self):
        V.positive(self.mass, "payload.mass", "kg")
        V.vec(self.first_moment, 3, "payload.first_moment")
        V.mat(self.inertia, 3, "payload.inertia", allow_diagonal=False)
        for k in ("length", "radius"):
            if getattr(self, k) is not None:
                V.positive(getattr(self, k), f"payload.{k}", "m")
        self.build()  # positive definite about the COM, triangle inequality, symmetry

    @classmethod
    def scaled_paper(cls, mass: float, length: float | None = 10.0, radius: float | None = 2.0) -> "PayloadSpec":
        """The paper's payload scaled linearly to ``mass`` (c_t and J_t ∝ m_t)."""
        s = V.positive(mass, "payload.mass", "kg") / 15000.0
        p = cls()
        return cls(float(mass), tuple(s * c for c in p.first_moment),
                   tuple(tuple(s * v for v in row) for row in p.inertia), length, radius)

    def build(self) -> Payload:
        """The :class:`~flexpin.payload.Payload`."""
        return Payload(float(self.mass), np.array(self.first_moment, dtype=float),
                       np.array(self.inertia, dtype=float), self.length, self.radius)


@dataclass(frozen=True)
class TrajectorySpec:
    """The prescribed joint motion: the paper's cycloid, or cycloidal blends through waypoints.

    Angles in rad: a tuple with one entry per joint, or one number for every joint.
    ``theta_start`` None means 0; ``theta_final`` (cycloid only) defaults to the paper's 0.4 rad.
    """

    kind: str = "cycloid"
    theta_start: tuple | float | None = None
    theta_final: tuple | float | None = 0.4
    T: float = 20.0
    waypoints: tuple = ()
    durations: tuple = ()

    def __post_init__(self):
        V.string(self.kind, "trajectory.kind", TRAJECTORIES)
        if self.kind == "cycloid":
            V.positive(self.T, "trajectory.T", "s")
            if self.waypoints or self.durations:
                raise InputError("trajectory.waypoints: only for kind = 'waypoints' (this trajectory is a cycloid)")
        else:
            if not self.waypoints:
                raise InputError("trajectory.waypoints: give at least one waypoint (a list of joint-angle lists)")
            if len(self.durations) != len(self.waypoints):
                raise InputError(f"trajectory.durations: expected one duration (s) per waypoint "
                                 f"({len(self.waypoints)}), got {len(self.durations)}")
            for i, d in enumerate(self.durations):
                V.positive(d, f"trajectory.durations[{i}]", "s")
            if self.theta_final not in (None, 0.4):
                raise InputError("trajectory.theta_final: not used with kind = 'waypoints' (the last waypoint is the end)")
            object.__setattr__(self, "theta_final", None)

    @property
    def duration(self) -> float:
        """Length of the motion (s)."""
        return float(self.T) if self.kind == "cycloid" else float(sum(self.durations))

    def build(self, kinematics):
        """The trajectory object (ρ_d, ρ̇_d, ρ̈_d) for a rigid model with ``kinematics.n`` joints."""
        from .trajectory import CycloidalTrajectory
        from .waypoints import WaypointTrajectory

        n = kinematics.n
        start = None if self.theta_start is None else V.vec(self.theta_start, n, "trajectory.theta_start", True)
        if self.kind == "cycloid":
            fin = V.vec(0.4 if self.theta_final is None else self.theta_final, n, "trajectory.theta_final", True)
            return CycloidalTrajectory(kinematics, np.array(fin), float(self.T), None if start is None else np.array(start))
        wps = [V.vec(w, n, f"trajectory.waypoints[{i}]") for i, w in enumerate(self.waypoints)]
        return WaypointTrajectory(kinematics, np.array(wps), np.array(self.durations, dtype=float),
                                  None if start is None else np.array(start))


def _pd_matrix(x, n: int, field_: str, scalar_ok: bool = True):
    """Validate a gain: a number > 0, n numbers > 0 (diagonal), or a symmetric PD n×n matrix."""
    if scalar_ok and isinstance(x, (int, float)) and not isinstance(x, bool):
        V.positive(x, field_)
        return
    if isinstance(x, (list, tuple)) and len(x) == n and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in x):
        for i, v in enumerate(x):
            V.positive(v, f"{field_}[{i}]")
        return
    M = np.array(V.mat(x, n, field_))
    if not np.allclose(M, M.T, rtol=1e-9, atol=1e-12 * max(1.0, np.abs(M).max())):
        raise InputError(f"{field_}: must be a symmetric {n}x{n} matrix")
    ev = np.linalg.eigvalsh(0.5 * (M + M.T))
    if ev.min() <= 0:
        raise InputError(f"{field_}: must be positive definite, its smallest eigenvalue is {ev.min():.3g}")


def _as_gain_array(x, n: int):
    a = np.asarray(x, dtype=float)
    if a.ndim == 0:
        return float(a)
    if a.ndim == 1:
        return np.diag(a)
    return a


@dataclass(frozen=True)
class ControllerSpec:
    """The control law and its gains (paper §4 defaults; None = computed by the paper's formula).

    Attributes
    ----------
    kind : "pd", "fixed" or "adaptive"
        PD only (â ≡ 0), fixed parameters (â ≡ a), adaptive (â(0) = ``a_hat0``, default 0).
    Omega_c : float
        Ω_c > 0 (rad/s), 1 in the paper.
    mu : float
        μ ∈ [0, 1), 0.99 in the paper.
    Lambda : float, 6 numbers or 6×6, optional
        Λ (default Ω_c·1).
    K_d : 6×6 or 6 numbers, optional
        Default Ω_c P_tᵀ(ρ̄_d) M_t P_t(ρ̄_d).
    Gamma : 10 numbers or 10×10, optional
        Adaptation gain (default: the paper's integral formula).
    a_hat0 : 10 numbers, optional
        Initial estimate â(0) of the adaptive law (default 0).
    design_payload_mass : float, optional
        Design K_d and Γ for the true payload scaled to this mass (kg) instead of the true one
        (the paper designs with the true payload).
    """

    kind: str = "adaptive"
    Omega_c: float = 1.0
    mu: float = 0.99
    Lambda: Any = None
    K_d: Any = None
    Gamma: Any = None
    a_hat0: tuple | None = None
    design_payload_mass: float | None = None

    def __post_init__(self):
        V.string(self.kind, "controller.kind", CONTROLLERS)
        V.positive(self.Omega_c, "controller.Omega_c", "rad/s")
        V.in_range(self.mu, "controller.mu", 0.0, 1.0)
        if self.Lambda is not None:
            _pd_matrix(self.Lambda, 6, "controller.Lambda")
        if self.K_d is not None:
            _pd_matrix(self.K_d, 6, "controller.K_d", scalar_ok=False)
        if self.kind != "adaptive":
            for k in ("Gamma", "a_hat0"):
                if getattr(self, k) is not None:
                    raise InputError(f"controller.{k}: only used by kind = 'adaptive' (this controller is {self.kind!r})")
        if self.Gamma is not None:
            _pd_matrix(self.Gamma, 10, "controller.Gamma", scalar_ok=False)
        if self.a_hat0 is not None:
            V.vec(self.a_hat0, 10, "controller.a_hat0")
        if self.design_payload_mass is not None:
            V.positive(self.design_payload_mass, "controller.design_payload_mass", "kg")

    def gains(self) -> dict:
        """The ``gains`` dict of :func:`flexpin.experiment.run_case` (only what is set here)."""
        g: dict[str, Any] = {"Omega_c": float(self.Omega_c), "mu": float(self.mu)}
        for k in ("Lambda", "K_d", "Gamma"):
            v = getattr(self, k)
            if v is not None:
                g[k] = _as_gain_array(v, 6 if k != "Gamma" else 10)
        if self.design_payload_mass is not None:
            g["design_payload_mass"] = float(self.design_payload_mass)
        return g


@dataclass(frozen=True)
class IntegratorSpec:
    """Integrator settings of :func:`flexpin.simulate`: relative tolerance and output spacing (s)."""

    rtol: float = 1e-6
    dt_out: float = 0.01

    def __post_init__(self):
        V.in_range(self.rtol, "integrator.rtol", 0.0, 0.1, lo_closed=False, hi_closed=True)
        V.positive(self.dt_out, "integrator.dt_out", "s")


@dataclass(frozen=True)
class OutputSpec:
    """Where results go: ``dir`` (None: not saved by :func:`run`), file stem ``name`` (default:
    the scenario or case name) and which ``files`` (``npz`` always; ``csv`` adds the tip errors)."""

    dir: str | None = None
    name: str | None = None
    files: tuple = OUTPUT_FILES

    def __post_init__(self):
        if self.dir is not None:
            if not isinstance(self.dir, (str, Path)) or not str(self.dir):
                raise InputError(f"output.dir: expected a folder path, got {self.dir!r}")
        if self.name is not None:
            _check_name(self.name, "output.name")
        if not isinstance(self.files, (list, tuple)):
            raise InputError(f"output.files: expected a list drawn from {list(OUTPUT_FILES)}, got {self.files!r}")
        for i, f in enumerate(self.files):
            V.string(f, f"output.files[{i}]", OUTPUT_FILES)
        if "npz" not in self.files:
            raise InputError(f"output.files: must include 'npz' (the result itself); allowed: {list(OUTPUT_FILES)}")


@dataclass(frozen=True)
class Scenario:
    """A whole run (or, with ``cases``, a sweep of runs).

    Attributes
    ----------
    name : str
        Used as the file stem of the results.
    description : str
    t_final : float
        End time (s), > 0; 30 in the paper (10 s of settling after the 20 s manoeuvre).
    robot, payload, trajectory, controller, integrator, output
        See the ``*Spec`` classes.
    cases : tuple of Scenario
        Fully resolved cases of a sweep (each the base scenario plus its overrides); empty for
        a single run.
    source : str or None
        The file it was loaded from.
    """

    name: str = "scenario"
    description: str = ""
    t_final: float = 30.0
    robot: RobotSpec = field(default_factory=RobotSpec)
    payload: PayloadSpec = field(default_factory=PayloadSpec)
    trajectory: TrajectorySpec = field(default_factory=TrajectorySpec)
    controller: ControllerSpec = field(default_factory=ControllerSpec)
    integrator: IntegratorSpec = field(default_factory=IntegratorSpec)
    output: OutputSpec = field(default_factory=OutputSpec)
    cases: tuple = ()
    source: str | None = None

    def __post_init__(self):
        _check_name(self.name, "name")
        V.string(self.description, "description")
        V.positive(self.t_final, "t_final", "s")
        if self.integrator.dt_out > self.t_final:
            raise InputError(f"integrator.dt_out: {self.integrator.dt_out:g} s is longer than t_final = {self.t_final:g} s")
        seen = set()
        for c in self.cases:
            n = c.file_name
            if n in seen:
                raise InputError(f"cases: two cases write the same file name {n!r}: give each a distinct name")
            seen.add(n)

    @property
    def file_name(self) -> str:
        """File stem of this run's results."""
        return self.output.name or self.name

    def expand(self) -> tuple["Scenario", ...]:
        """The runs this scenario stands for: its cases, or itself."""
        return self.cases or (self,)

    def to_dict(self) -> dict:
        """A plain (TOML/JSON-able) dict that :func:`scenario_from_dict` turns back into this scenario."""
        r = self.robot
        robot: dict[str, Any] = {"ee_frame": r.ee_frame, "rigid": r.rigid, "n_quadrature": r.n_quadrature,
                                 "flexible": {k: asdict(b) for k, b in r.flexible}}
        robot["preset" if r.preset else "urdf"] = r.preset or r.urdf
        d: dict[str, Any] = {"name": self.name, "description": self.description, "t_final": self.t_final,
                             "robot": robot, "payload": _drop_none(asdict(self.payload)),
                             "trajectory": _drop_none(asdict(self.trajectory)),
                             "controller": _drop_none(asdict(self.controller)),
                             "integrator": asdict(self.integrator), "output": _drop_none(asdict(self.output))}
        d["payload"] = _listify(d["payload"])
        d["trajectory"] = _listify(d["trajectory"])
        unused = ("waypoints", "durations") if self.trajectory.kind == "cycloid" else ("T", "theta_final")
        for k in unused:
            d["trajectory"].pop(k, None)
        d["controller"] = _listify(d["controller"])
        d["output"] = _listify(d["output"])
        if self.cases:
            d["cases"] = [c.to_dict() for c in self.cases]
        return d

    def summary(self) -> str:
        """One line describing the run."""
        r = self.robot
        arm = r.preset or Path(r.urdf).name
        flex = "rigid" if r.rigid or not r.flexible else "flexible " + "+".join(k for k, _ in r.flexible)
        tr = self.trajectory
        path = (f"cycloid T = {tr.T:g} s" if tr.kind == "cycloid"
                else f"{len(tr.waypoints)} waypoints in {tr.duration:g} s")
        return (f"{self.file_name}: {arm} ({flex}), payload {self.payload.mass:g} kg, {path}, "
                f"{self.controller.kind} (Omega_c = {self.controller.Omega_c:g}, mu = {self.controller.mu:g}), "
                f"t_final = {self.t_final:g} s")


def _drop_none(d: dict) -> dict:
    return {k: v for k, v in d.items() if v is not None}


def _listify(x):
    if isinstance(x, dict):
        return {k: _listify(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_listify(v) for v in x]
    return x


# ============================================================================ dict/TOML → Scenario
_TOP_KEYS = ("name", "description", "t_final", "robot", "payload", "trajectory", "controller",
             "integrator", "output", "cases")
_ROBOT_KEYS = ("preset", "urdf", "ee_frame", "rigid", "flexible", "n_quadrature")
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
    base_beams = srms_beams() if kw.get("preset", "srms") == "srms" else {}
    flex = _table(d, "flexible", "robot.flexible") if "flexible" in d else None
    if flex is None:
        beams = dict(base_beams)
    else:
        beams = dict(base_beams)
        for link, bd in flex.items():
            where = f"robot.flexible.{link}"
            if not isinstance(bd, Mapping):
                raise InputError(f"{where}: expected a table of beam properties ({', '.join(_BEAM_FIELDS)})")
            beams[link] = _beam(dict(bd), base_beams.get(link), where)
    return RobotSpec(flexible=tuple(beams.items()), **kw)


def _beam(d: dict, base: Beam | None, where: str) -> Beam:
    V.check_keys(d, _BEAM_FIELDS, where)
    kw = asdict(base) if base is not None else {}
    for k, v in d.items():
        if k == "n_bending":
            kw[k] = V.integer(v, f"{where}.{k}", 0, 6)
        elif k in ("stretch", "torsion"):
            kw[k] = V.boolean(v, f"{where}.{k}")
        elif k == "damping_ratio":
            kw[k] = V.in_range(v, f"{where}.{k}", 0.0, 1.0)
        else:
            unit = {"length": "m", "rho_A": "kg/m", "EI_y": "N m^2", "EI_z": "N m^2", "EA": "N",
                    "rho_J": "kg m", "GJ": "N m^2"}[k]
            kw[k] = V.positive(v, f"{where}.{k}", unit)
    required = list(_BEAM_REQUIRED)
    if kw.get("stretch", True):
        required.append("EA")
    if kw.get("torsion", True):
        required += ["rho_J", "GJ"]
    for k in required:
        if k not in kw:
            raise InputError(f"{where}.{k}: missing; a flexible link needs {', '.join(required)} "
                             f"(EA with stretch = true, rho_J and GJ with torsion = true)")
    try:
        return Beam(**kw)
    except InputError as exc:
        msg = str(exc)
        raise InputError(V.one_line(msg.replace("Beam.", f"{where}.", 1) if msg.startswith("Beam") else f"{where}: {msg}")) from exc


def _payload(d: dict) -> PayloadSpec:
    V.check_keys(d, _PAYLOAD_KEYS, "payload")
    draw = {k: V.positive(d[k], f"payload.{k}", "m") for k in ("length", "radius") if k in d}
    if "mass" in d:
        V.positive(d["mass"], "payload.mass", "kg")
    given = [k for k in ("mass", "first_moment", "inertia") if k in d]
    if not given:
        return PayloadSpec(**draw) if draw else PayloadSpec()
    if given == ["mass"]:
        return PayloadSpec.scaled_paper(float(d["mass"]), **draw) if draw else PayloadSpec.scaled_paper(float(d["mass"]))
    missing = [k for k in ("mass", "first_moment", "inertia") if k not in d]
    if missing:
        raise InputError(f"payload.{missing[0]}: missing: give mass, first_moment and inertia together "
                         f"(or mass alone for the paper's payload scaled linearly)")
    return PayloadSpec(float(d["mass"]), V.vec(d["first_moment"], 3, "payload.first_moment"),
                       V.mat(d["inertia"], 3, "payload.inertia"), **draw)


def _trajectory(d: dict) -> TrajectorySpec:
    V.check_keys(d, _TRAJ_KEYS, "trajectory")
    kw: dict[str, Any] = {}
    if "kind" in d:
        kw["kind"] = V.string(d["kind"], "trajectory.kind", TRAJECTORIES)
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
            raise InputError("trajectory.waypoints: expected a list of joint-angle lists, e.g. [[0.1, 0.2, ...], [...]]")
        kw["waypoints"] = tuple(tuple(V.number(x, f"trajectory.waypoints[{i}][{j}]") for j, x in enumerate(r))
                                for i, r in enumerate(w))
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


def _single(d: dict, base_dir: Path, source: str | None, default_name: str) -> Scenario:
    kw: dict[str, Any] = {"name": _check_name(d.get("name", default_name), "name"), "source": source}
    if "description" in d:
        kw["description"] = V.string(d["description"], "description")
    if "t_final" in d:
        kw["t_final"] = V.positive(d["t_final"], "t_final", "s")
    for key, fn in (("payload", _payload), ("trajectory", _trajectory), ("controller", _controller),
                    ("integrator", _integrator), ("output", _output)):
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
    V.check_keys(d, _TOP_KEYS, "")
    V.check_finite(d)
    default_name = Path(source).stem if source else "scenario"
    cases_raw = d.pop("cases", None)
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
            merged = _merge(d, c)
            if "output" in merged and "name" in merged["output"] and "name" not in c.get("output", {}):
                merged["output"] = {k: v for k, v in merged["output"].items() if k != "name"}
            cases.append(_single(merged, base_dir, source, default_name))
        except InputError as exc:
            raise InputError(f"cases[{i}].{exc}") from exc
    return replace(base, cases=tuple(cases))


def packaged_scenarios() -> list[str]:
    """Names of the scenario files shipped with flexpin (``flexpin run paper`` finds them)."""
    from importlib.resources import files

    return sorted(p.name[:-5] for p in files("flexpin.scenarios").iterdir() if p.name.endswith(".toml"))


def _find(path) -> Path:
    p = Path(path).expanduser()
    if p.is_file():
        return p
    from importlib.resources import files

    name = p.name[:-5] if p.name.endswith(".toml") else p.name
    if p.parent == Path(".") and name in packaged_scenarios():
        return Path(str(files("flexpin.scenarios").joinpath(f"{name}.toml")))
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


# ============================================================================ model-level checks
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
        lines = [ln.strip()[len("Error:"):].strip() for ln in chatter.splitlines() if ln.strip().startswith("Error:")]
        why = lines[0] if lines else V.one_line(err)
        raise InputError(f"{field_}: {p.name} is not a valid URDF: {V.one_line(why)}")
    return model


def _check_names(model, robot: RobotSpec, path: str) -> None:
    import pinocchio as pin

    frames = [f.name for f in model.frames]
    links = [f.name for f in model.frames if f.type == pin.FrameType.BODY]
    name = Path(path).name
    if robot.ee_frame not in frames:
        close = difflib.get_close_matches(robot.ee_frame, frames, n=1)
        hint = f"did you mean {close[0]!r}? " if close else ""
        raise InputError(f"robot.ee_frame: no frame named {robot.ee_frame!r} in {name}; {hint}"
                         f"frames: {', '.join(frames[1:])}")
    for link in robot.beams:
        if link not in links:
            close = difflib.get_close_matches(link, links, n=1)
            hint = f"did you mean {close[0]!r}? " if close else ""
            raise InputError(f"robot.flexible.{link}: no link named {link!r} in {name}; {hint}links: {', '.join(links)}")
    if model.nv < 6:
        raise InputError(f"robot: the mu-tip controller needs at least 6 actuated joints (a 6-dof tip pose); "
                         f"{name} has {model.nv}")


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
    (:func:`flexpin.validate.check_path`).  Simulates nothing, writes nothing.

    Raises
    ------
    InputError, SingularityError
    """
    out = []
    for i, c in enumerate(scenario.expand()):
        pre = f"cases[{i}]." if scenario.cases else ""
        try:
            payload = c.payload.build()
            arm = c.robot.build(payload)
            traj = c.trajectory.build(arm.rigid)
            V.check_path(arm.rigid, traj.joint, c.trajectory.duration)
            _check_gains(c.controller, payload, traj)
            _check_start(traj)
        except FlexpinError as exc:
            raise type(exc)(V.one_line(f"{pre}{exc}")) from exc
        out.append(Prepared(c, arm, payload, traj))
    return out


def _check_gains(ctl: ControllerSpec, payload: Payload, trajectory) -> None:
    """Design the gains as the controllers will (paper formulas, the true payload) so that their
    objections — e.g. a path that does not excite a parameter of Γ's integral — come before the run."""
    try:
        from .control import PaperGains
    except ImportError:
        return
    g = ctl.gains()
    m = g.pop("design_payload_mass", None)
    try:
        PaperGains.design(payload if m is None else payload.scaled(m), trajectory, **g)
    except InputError as exc:
        msg = str(exc)
        raise InputError(V.one_line("controller." + msg[len("gains."):] if msg.startswith("gains.") else msg)) from exc


def _run_case_accepts(key: str) -> bool:
    import inspect

    try:
        fn = importlib.import_module("flexpin.experiment").run_case
        params = inspect.signature(fn).parameters
    except (ImportError, AttributeError, TypeError, ValueError):
        return False
    return key in params or any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())


def _check_start(trajectory) -> None:
    """The arm starts at rest at θ(0) of the path; refuse θ(0) ≠ 0 if run_case cannot start there."""
    if np.any(trajectory.theta_start != 0.0) and not _run_case_accepts("q0"):
        raise InputError("trajectory.theta_start: must be 0 with this flexpin.experiment (its run_case has no "
                         "q0, so the arm would start at theta = 0, away from the path): start the path at 0")


def _initial_q(prep: "Prepared") -> np.ndarray | None:
    """q(0) = col{θ(0) of the path, q_e = 0}, or None for the default θ(0) = 0."""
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
    """
    prepared = prepare(scenario)
    d = output_dir(scenario, out)
    if d is not None:
        V.check_writable_dir(d, "--out" if out is not None else "output.dir")
    return prepared


# ============================================================================ running
class RunInterrupted(Interrupted):
    """:func:`run` was stopped by Ctrl-C or SIGTERM.

    Attributes
    ----------
    signum : int
    case : str
        The case that was running.
    written : list of Path
        Complete files on disk (earlier cases of a sweep, or this case if the signal came while
        its files were being written — writing is never cut short).
    results : list of Result
        The results completed before the interruption.
    """

    def __init__(self, signum: int, case: str, written: list, results: list, during_write: bool):
        super().__init__(signum)
        self.case, self.written, self.results, self.during_write = case, written, results, during_write

    def __str__(self) -> str:
        import signal as _s

        sig = _s.Signals(self.signum).name
        if self.during_write:
            what = f"interrupted by {sig} after the files of case {self.case!r} were written"
        else:
            what = f"interrupted by {sig} while running case {self.case!r}: no file written for it"
        files = f"; complete files: {', '.join(str(p) for p in self.written)}" if self.written else "; no files written"
        return what + files


def _experiment():
    try:
        return importlib.import_module("flexpin.experiment")
    except ImportError as exc:
        if "flexpin.experiment" not in str(exc):
            raise
        raise FlexpinError("run: flexpin.experiment (the controllers and run_case) is not installed") from exc


def write_outputs(result, out_dir, name: str, files=OUTPUT_FILES) -> list[Path]:
    """Write one run's files atomically; returns the files written.

    ``npz`` alone: :func:`flexpin.results.save_result`; with ``csv``:
    :func:`flexpin.experiment.write_case` (``name.npz`` + ``name_errors.csv``).
    """
    out_dir = Path(out_dir)
    if "csv" in files:
        written = _experiment().write_case(result, out_dir, name)
        paths = [Path(v) for v in (written.values() if isinstance(written, Mapping) else written or [])
                 if isinstance(v, (str, Path))]
        return paths or sorted(out_dir.glob(f"{name}*"))
    return [save_result(result, out_dir / f"{name}.npz")]


def run(scenario: Scenario, *, out=None, progress: bool = False, prepared: list[Prepared] | None = None):
    """Run a scenario (every case of a sweep) through :func:`flexpin.experiment.run_case`.

    Everything is validated first (:func:`check_scenario`); a bad input raises before anything is
    simulated or written.  Each case's files are written atomically as soon as it finishes
    (when an output folder is set); a diverged or failed run keeps its data up to the last good
    time, with ``status`` and ``message`` saying what happened.

    Parameters
    ----------
    scenario : Scenario
    out : path, optional
        Output folder (overrides ``scenario.output.dir``); without one nothing is saved.
    progress : bool
        Show a progress bar with ETA per case.
    prepared : list of Prepared, optional
        The output of :func:`check_scenario` if it was already called.

    Returns
    -------
    Result or list of Result
        One result for a single run; a list (one per case) for a sweep.

    Raises
    ------
    InputError, SingularityError
        Bad input (nothing run, nothing written).
    RunInterrupted
        Ctrl-C or SIGTERM; files are complete or absent and the exception lists them.
    """
    prepared = check_scenario(scenario, out) if prepared is None else prepared
    d = output_dir(scenario, out)
    exp = _experiment()
    results, written = [], []
    current, writing = scenario.name, False
    try:
        with interrupt_on_signals():
            for prep in prepared:
                c = prep.scenario
                current, writing = c.file_name, False
                ctl = c.controller
                a0 = None if ctl.a_hat0 is None else np.array(ctl.a_hat0, dtype=float)
                t0 = time.perf_counter()
                q0 = _initial_q(prep)
                extra = {} if q0 is None else {"q0": q0}  # the arm starts at rest on the path
                res = exp.run_case(ctl.kind, payload=prep.payload, t_final=float(c.t_final), arm=prep.arm,
                                   trajectory=prep.trajectory, gains=ctl.gains(), a_hat0=a0,
                                   rtol=float(c.integrator.rtol), dt_out=float(c.integrator.dt_out),
                                   progress=progress, name=c.file_name, **extra)
                res.meta = dict(res.meta or {})
                res.meta.setdefault("name", c.file_name)
                res.meta["scenario"] = c.to_dict()
                res.meta.setdefault("wall_s", time.perf_counter() - t0)
                if d is not None:
                    writing = True
                    with deferred_interrupts():
                        written += write_outputs(res, d, c.file_name, c.output.files)
                    writing = False
                results.append(res)
    except KeyboardInterrupt as exc:
        import signal as _s

        # a signal that arrives while files are written is held until they are complete
        # (deferred_interrupts), so `writing` here means "this case's files are on disk"
        signum = getattr(exc, "signum", int(_s.SIGINT))
        if writing:
            results.append(res)
        raise RunInterrupted(signum, current, written, results, writing) from None
    return results if scenario.cases else results[0]


# ============================================================================ command line
def _flag_overrides(args) -> dict:
    o: dict[str, Any] = {}
    if getattr(args, "controller", None):
        o["controller"] = {"kind": args.controller}
    if getattr(args, "payload_mass", None) is not None:
        o["payload"] = {"mass": args.payload_mass}
    if getattr(args, "t_final", None) is not None:
        o["t_final"] = args.t_final
    return o


def scenario_from_args(args) -> Scenario:
    """The Scenario of ``flexpin run``/``check`` arguments: the file (if any) with the flags
    merged over it, or — without a file — the paper's defaults with the flags."""
    o = _flag_overrides(args)
    if args.scenario:
        sc = load_scenario(args.scenario, o)
        changed = [f for f, k in (("--controller", "controller"), ("--payload-mass", "payload")) if k in o]
        if sc.cases and changed:
            raise InputError(f"{changed[0]}: not allowed with a sweep scenario (its cases would keep their "
                             f"names but not their meaning); edit the [[cases]] instead")
        if changed:  # the file's name no longer says what runs: name the result after the run
            name = f"{sc.name}_{sc.controller.kind}_{sc.payload.mass:g}kg".replace("+", "")
            sc = replace(sc, name=name, output=replace(sc.output, name=None))
        return sc
    if "controller" not in o:
        raise InputError("scenario: give a SCENARIO.toml or --controller {pd,fixed,adaptive}")
    mass = 15000.0 if args.payload_mass is None else args.payload_mass
    o["name"] = f"{args.controller}_{mass:g}kg".replace("+", "")  # as flexpin.experiment.case_name
    return scenario_from_dict(o, source=None)


def _status_line(res, files) -> str:
    name = (res.meta or {}).get("name", "run")
    where = f" -> {', '.join(str(f) for f in files)}" if files else ""
    if res.status == "ok":
        return f"{name}: ok, t = {res.t_end:g} s{where}"
    kept = f"data up to t = {res.t_end:.4g} s kept" + (f" in {', '.join(str(f) for f in files)}" if files else "")
    if res.status == "diverged":
        return f"{name}: UNSTABLE ({V.one_line(res.message)}); {kept}"
    return f"{name}: FAILED ({V.one_line(res.message)}; last good time t = {res.t_end:.4g} s); {kept}"


def _viewer_ports() -> tuple[int, int]:
    """(first port, how many are tried) of the viewer's live server."""
    try:
        vm = importlib.import_module("flexpin.viz_meshcat")
        return int(getattr(vm, "DEFAULT_PORT", 7000)), int(getattr(vm, "PORT_TRIES", 1))
    except ImportError:
        return 7000, 1


def _view(results, arms, port, hold) -> None:
    """Play each result in meshcat (one server per result) until Ctrl-C or ``hold`` seconds."""
    viz = importlib.import_module("flexpin.viz")
    views = []
    try:
        for res, arm in zip(results, arms):
            live = viz.play(res, arm=arm, port=port, title=str((res.meta or {}).get("name", "")))
            views.append(live)
            server = getattr(live, "server", None)
            if server is not None and getattr(server, "moved", False):
                print(f"port {server.requested_port} is in use; using {server.port}", file=sys.stderr)
            print(f"view {(res.meta or {}).get('name', '')}: open {live.url}", flush=True)
        print("Ctrl-C to stop the viewer" if hold is None else f"serving for {hold:g} s", file=sys.stderr, flush=True)
        try:
            if hold is not None:
                time.sleep(hold)
            else:
                while True:
                    time.sleep(3600)
        except KeyboardInterrupt:
            pass
    finally:
        for live in views:
            live.close()


def _cmd_run(args) -> int:
    try:
        sc = scenario_from_args(args)
        if args.view:
            if importlib.util.find_spec("flexpin.viz") is None:
                raise InputError("--view: the viewer (flexpin.viz) is not installed")
            first, tries = _viewer_ports()
            V.check_port_free(first if args.port is None else args.port, "--port", tries=tries)
        d = output_dir(sc, args.out)
        if d is None:
            raise InputError("output.dir: not set: give --out DIR or [output] dir = \"...\" in the scenario")
        prepared = check_scenario(sc, args.out)
    except FlexpinError as exc:
        print(f"flexpin: error: {V.one_line(exc)}", file=sys.stderr)
        return 2
    if not args.quiet:
        for c in sc.expand():
            print(f"running {c.summary()}", file=sys.stderr)
    try:
        out = run(sc, out=d, progress=not args.quiet, prepared=prepared)
    except RunInterrupted as exc:
        print(f"flexpin: {exc}", file=sys.stderr)
        return SIGNAL_EXIT.get(exc.signum, 130)
    except SimulationDiverged as exc:  # a run_case that raises instead of returning status "diverged"
        print(f"flexpin: UNSTABLE: {V.one_line(exc)} (t = {exc.t:.4g} s; no data returned, nothing written)",
              file=sys.stderr)
        return 1
    except FlexpinError as exc:
        print(f"flexpin: error: {V.one_line(exc)}", file=sys.stderr)
        return 2
    results = out if isinstance(out, list) else [out]
    code = 0
    for res in results:
        name = (res.meta or {}).get("name", "run")
        files = sorted(d.glob(f"{name}.npz")) + sorted(d.glob(f"{name}_*.csv"))
        print(_status_line(res, files))
        if res.status != "ok":
            code = 1
    if args.view:
        try:
            _view(results, [p.arm for p in prepared], args.port, args.hold)
        except (FlexpinError, OSError, RuntimeError) as exc:
            print(f"flexpin: error: --view: {V.one_line(exc)} (the result files were written to {d})", file=sys.stderr)
            return 2
        except KeyboardInterrupt:
            pass
    return code


def _cmd_check(args) -> int:
    try:
        sc = scenario_from_args(args)
        check_scenario(sc, args.out)
    except FlexpinError as exc:
        print(f"flexpin: error: {V.one_line(exc)}", file=sys.stderr)
        return 2
    n = len(sc.expand())
    print(f"{sc.source or sc.name}: ok ({n} case{'s' if n != 1 else ''}; nothing run)")
    for c in sc.expand():
        print(f"  {c.summary()}")
    return 0


def _positive_float(s: str) -> float:
    try:
        return float(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {s!r}") from None


def _add_overrides(p: argparse.ArgumentParser) -> None:
    p.add_argument("--controller", choices=CONTROLLERS, help="control law (overrides [controller] kind)")
    p.add_argument("--payload-mass", type=_positive_float, metavar="M",
                   help="payload mass in kg: the paper's payload scaled linearly (overrides [payload])")
    p.add_argument("--t-final", type=_positive_float, metavar="T", help="end time in s (overrides t_final)")
    p.add_argument("--out", metavar="DIR", help="output folder (overrides [output] dir)")


def add_cli(subparsers) -> None:
    """Register ``flexpin run`` and ``flexpin check``."""
    r = subparsers.add_parser(
        "run", help="run a scenario file, or one controller on the paper's manoeuvre",
        description="Run SCENARIO.toml (a file, or a packaged name: " + ", ".join(packaged_scenarios())
                    + "), or with --controller the paper's run with that controller. Flags override the file. "
                      "Exit 0 ok, 1 unstable/failed run (data kept), 2 bad input (nothing written), "
                      "130/143 interrupted.")
    r.add_argument("scenario", nargs="?", metavar="SCENARIO.toml")
    _add_overrides(r)
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.add_argument("--view", action="store_true", help="animate the result in meshcat after the run")
    r.add_argument("--port", type=int, metavar="PORT",
                   help="first meshcat web port tried by --view (default 7000; a busy one moves on to the next)")
    r.add_argument("--hold", type=float, metavar="SECONDS",
                   help="with --view: serve for this long, then exit (default: until Ctrl-C)")
    r.set_defaults(func=_cmd_run)
    c = subparsers.add_parser("check", help="validate a scenario file without running it",
                              description="Every check of `flexpin run` (file, keys, values, URDF, names, "
                                          "singular paths, output folder) without simulating or writing.")
    c.add_argument("scenario", nargs="?", metavar="SCENARIO.toml")
    _add_overrides(c)
    c.set_defaults(func=_cmd_check)
