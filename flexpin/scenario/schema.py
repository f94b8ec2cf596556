"""The typed scenario: frozen dataclasses with their defaults (the paper's run) and checks.

Defaults live in code (the paper's run: SRMS with flexible booms, the 15 t payload, the 0.4 rad
cycloid in 20 s, the adaptive μ-tip controller with the paper's gains, 30 s); a file overrides
only what it names.  A minimal file::

    name = "paper-pd"
    [controller]
    kind = "pd"

Tables and keys (every key optional)::

    name, description, t_final                    # top level (t_final in s, default 30)
    [robot]       preset = "srms" | urdf = "arm.urdf" (relative to the file), ee_frame, rigid,
                  n_quadrature, gravity = [gx, gy, gz] (m/s^2, base frame; default 0: in orbit),
                  [robot.flexible.<link>] length rho_A EI_y EI_z EA rho_J GJ
                  n_bending stretch torsion damping_ratio geometric_stiffening n_stretch (SRMS, or
                  a URDF link with a <flexpin:beam> element: overrides of its properties; other
                  links: all of them)
    [payload]     mass (alone: the paper's payload scaled linearly), first_moment, inertia
                  (3x3, or its diagonal; about the end-effector origin), length, radius
    [trajectory]  kind = "cycloid": theta_start, theta_final (list, or one number for all), T
                  kind = "waypoints": theta_start, waypoints = [[...], ...], durations = [...]
                  drive = "controller" (default) | "prescribed" (the joints follow the path
                  exactly, no [controller]; records the torques it needs: flexpin.sim.prescribed)
    [controller]  kind = "pd" | "fixed" | "adaptive", Omega_c, mu, Lambda, K_d, Gamma, a_hat0,
                  design_payload_mass (design K_d, Γ for this mass instead of the true payload)
    [integrator]  rtol, dt_out
    [output]      dir (relative to the working folder), name, files = ["npz", "csv"]
    [[cases]]     a sweep: each case has a name and overrides any of the above (payload.mass
                  alone scales the base payload linearly)
    [sweep]       grids, Monte-Carlo draws and searches over these fields: read by
                  ``flexpin sweep`` (:mod:`flexpin.study.spec`), refused here

Python API: :func:`load_scenario`, :func:`check_scenario`, :func:`run`; command line: ``flexpin run``
and ``flexpin check`` (:func:`add_cli`).  Bad input raises :class:`~flexpin.errors.InputError`
with a one-line message naming the field, before anything is simulated or written.
"""

from __future__ import annotations

import re
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from ..control.digital import DigitalLoop
from ..control.trajectory import CycloidalTrajectory
from ..control.waypoints import WaypointTrajectory
from ..errors import InputError
from ..model.arm import FlexibleArm
from ..model.beam import Beam, srms_beams
from ..model.payload import Payload
from ..model.presets import srms_urdf_path
from ..model.urdf_tags import read_beam_tags, tagged_links
from ..sim.run_inputs import output_count
from . import validate as V
from .urdf_file import _check_names, _parse_urdf

CONTROLLERS = ("pd", "fixed", "adaptive")
TRAJECTORIES = ("cycloid", "waypoints")
DRIVES = ("controller", "prescribed")
PRESETS = ("srms",)
OUTPUT_FILES = ("npz", "csv")
_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")
_BEAM_FIELDS = tuple(f.name for f in fields(Beam))


def _check_name(x: Any, field_: str) -> str:
    s = V.string(x, field_)
    if not _NAME_RE.match(s):
        raise InputError(
            f"{field_}: {s!r} is not a usable file name: use letters, digits, '.', '_' and '-' "
            f"(starting with a letter or digit)"
        )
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
        True ignores ``flexible`` and the URDF's ``<flexpin:beam>`` elements (a rigid arm).
    flexible : tuple of (link name, Beam)
        Flexible links; the SRMS preset's two booms by default.  With ``urdf``, the links that
        carry a ``<flexpin:beam>`` element are flexible too (:mod:`flexpin.model.urdf_tags`);
        an entry here replaces a link's element.
    n_quadrature : int
        Gauss stations per flexible link.
    gravity : tuple of 3 floats
        Gravitational acceleration in the base frame (m/s²); zero (in orbit) by default.
    """

    preset: str | None = "srms"
    urdf: str | None = None
    ee_frame: str = "ee"
    rigid: bool = False
    flexible: tuple = field(default_factory=lambda: tuple(srms_beams().items()))
    n_quadrature: int = 8
    gravity: tuple = (0.0, 0.0, 0.0)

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
        V.vec(list(self.gravity), 3, "robot.gravity")
        for name, beam in self.flexible:
            if not isinstance(beam, Beam):
                raise InputError(f"robot.flexible.{name}: expected a flexpin.Beam")

    @property
    def beams(self) -> dict[str, Beam]:
        """Flexible links as a dict (empty for a rigid arm)."""
        return {} if self.rigid else dict(self.flexible)

    def build(self, payload: Payload | None, controlled: bool = True):
        """The :class:`~flexpin.model.arm.FlexibleArm` (parses the URDF; URDF and name errors named;
        ``controlled`` False: a prescribed run, which needs no 6 joints for the μ-tip laws)."""

        path = str(srms_urdf_path()) if self.preset == "srms" else self.urdf
        model = _parse_urdf(path, "robot.urdf")
        _check_names(model, self, path, controlled)
        try:
            beams = self.beams
            if self.urdf is not None and not self.rigid:
                # a URDF's <flexpin:beam> links, with [robot.flexible.<link>] over them (for the
                # preset, ``flexible`` already holds its booms with the file's overrides)
                beams = {**read_beam_tags(path, model, self.ee_frame), **beams}
            arm = FlexibleArm(
                model, self.ee_frame, beams, payload, self.n_quadrature, urdf_path=path, gravity=self.gravity
            )
        except InputError as exc:
            msg = str(exc)
            for a, b in (
                ("urdf:", "robot.urdf:"),
                ("flexible[", "robot.flexible["),
                ("ee_frame:", "robot.ee_frame:"),
                ("n_quadrature:", "robot.n_quadrature:"),
                ("model:", "robot.urdf:"),
            ):
                if msg.startswith(a):
                    msg = b + msg[len(a) :]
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
        return cls(
            float(mass),
            tuple(s * c for c in p.first_moment),
            tuple(tuple(s * v for v in row) for row in p.inertia),
            length,
            radius,
        )

    def build(self) -> Payload:
        """The :class:`~flexpin.model.payload.Payload`."""
        return Payload(
            float(self.mass),
            np.array(self.first_moment, dtype=float),
            np.array(self.inertia, dtype=float),
            self.length,
            self.radius,
        )


@dataclass(frozen=True)
class TrajectorySpec:
    """The prescribed joint motion: the paper's cycloid, or cycloidal blends through waypoints.

    Angles in rad: a tuple with one entry per joint, or one number for every joint.
    ``theta_start`` None means 0; ``theta_final`` (cycloid only) defaults to the paper's 0.4 rad.
    ``drive``: "controller" (the controller tracks the path) or "prescribed" (the joints follow it).
    """

    kind: str = "cycloid"
    theta_start: tuple | float | None = None
    theta_final: tuple | float | None = 0.4
    T: float = 20.0
    waypoints: tuple = ()
    durations: tuple = ()
    drive: str = "controller"

    def __post_init__(self):
        V.string(self.kind, "trajectory.kind", TRAJECTORIES)
        V.string(self.drive, "trajectory.drive", DRIVES)
        if self.kind == "cycloid":
            V.positive(self.T, "trajectory.T", "s")
            if self.waypoints or self.durations:
                raise InputError("trajectory.waypoints: only for kind = 'waypoints' (this trajectory is a cycloid)")
        else:
            if not self.waypoints:
                raise InputError("trajectory.waypoints: give at least one waypoint (a list of joint-angle lists)")
            if len(self.durations) != len(self.waypoints):
                raise InputError(
                    f"trajectory.durations: expected one duration (s) per waypoint "
                    f"({len(self.waypoints)}), got {len(self.durations)}"
                )
            for i, d in enumerate(self.durations):
                V.positive(d, f"trajectory.durations[{i}]", "s")
            if self.theta_final not in (None, 0.4):
                raise InputError(
                    "trajectory.theta_final: not used with kind = 'waypoints' (the last waypoint is the end)"
                )
            object.__setattr__(self, "theta_final", None)

    @property
    def duration(self) -> float:
        """Length of the motion (s)."""
        return float(self.T) if self.kind == "cycloid" else float(sum(self.durations))

    def build(self, kinematics):
        """The trajectory object (ρ_d, ρ̇_d, ρ̈_d) for a rigid model with ``kinematics.n`` joints."""

        n = kinematics.n
        start = None if self.theta_start is None else V.vec(self.theta_start, n, "trajectory.theta_start", True)
        if self.kind == "cycloid":
            fin = V.vec(0.4 if self.theta_final is None else self.theta_final, n, "trajectory.theta_final", True)
            return CycloidalTrajectory(
                kinematics, np.array(fin), float(self.T), None if start is None else np.array(start)
            )
        wps = [V.vec(w, n, f"trajectory.waypoints[{i}]") for i, w in enumerate(self.waypoints)]
        return WaypointTrajectory(
            kinematics, np.array(wps), np.array(self.durations, dtype=float), None if start is None else np.array(start)
        )


def _pd_matrix(x, n: int, field_: str, scalar_ok: bool = True):
    """Validate a gain: a number > 0, n numbers > 0 (diagonal), or a symmetric PD n×n matrix."""
    if scalar_ok and isinstance(x, (int, float)) and not isinstance(x, bool):
        V.positive(x, field_)
        return
    if (
        isinstance(x, (list, tuple))
        and len(x) == n
        and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in x)
    ):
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
    digital : table, optional
        Run the law as a digital controller (``[controller.digital]``: ``rate`` in Hz, and
        optionally ``noise`` and ``quantization`` tables per measured signal, ``torque_limit``,
        ``seed``; :class:`flexpin.DigitalLoop`).
    """

    kind: str = "adaptive"
    Omega_c: float = 1.0
    mu: float = 0.99
    Lambda: Any = None
    K_d: Any = None
    Gamma: Any = None
    a_hat0: tuple | None = None
    design_payload_mass: float | None = None
    digital: dict | None = None

    def __post_init__(self):
        V.string(self.kind, "controller.kind", CONTROLLERS)
        if self.digital is not None:
            self.digital_loop()  # (checks it)
        V.positive(self.Omega_c, "controller.Omega_c", "rad/s")
        V.in_range(self.mu, "controller.mu", 0.0, 1.0)
        if self.Lambda is not None:
            _pd_matrix(self.Lambda, 6, "controller.Lambda")
        if self.K_d is not None:
            _pd_matrix(self.K_d, 6, "controller.K_d", scalar_ok=False)
        if self.kind != "adaptive":
            for k in ("Gamma", "a_hat0"):
                if getattr(self, k) is not None:
                    raise InputError(
                        f"controller.{k}: only used by kind = 'adaptive' (this controller is {self.kind!r})"
                    )
        if self.Gamma is not None:
            _pd_matrix(self.Gamma, 10, "controller.Gamma", scalar_ok=False)
        if self.a_hat0 is not None:
            V.vec(self.a_hat0, 10, "controller.a_hat0")
        if self.design_payload_mass is not None:
            V.positive(self.design_payload_mass, "controller.design_payload_mass", "kg")

    def digital_loop(self) -> DigitalLoop | None:
        """The :class:`~flexpin.DigitalLoop` of ``[controller.digital]``, or None (a continuous law)."""
        if self.digital is None:
            return None
        if not isinstance(self.digital, dict):
            raise InputError("controller.digital: expected a table ([controller.digital] with rate = ... Hz)")
        known = {f.name for f in fields(DigitalLoop)}
        for k in self.digital:
            if k not in known:
                raise InputError(f"controller.digital.{k}: unknown key; the keys are {sorted(known)}")
        if "rate" not in self.digital:
            raise InputError("controller.digital.rate: missing; give the control rate in Hz")
        try:
            return DigitalLoop(**self.digital)
        except InputError as exc:
            raise InputError(f"controller.{exc}") from None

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
            raise InputError(
                f"integrator.dt_out: {self.integrator.dt_out:g} s is longer than t_final = {self.t_final:g} s"
            )
        output_count(self.t_final, self.integrator.dt_out, "integrator.dt_out")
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
        robot: dict[str, Any] = {
            "ee_frame": r.ee_frame,
            "rigid": r.rigid,
            "n_quadrature": r.n_quadrature,
            "flexible": {k: asdict(b) for k, b in r.flexible},
        }
        if any(r.gravity):
            robot["gravity"] = list(r.gravity)
        robot["preset" if r.preset else "urdf"] = r.preset or r.urdf
        d: dict[str, Any] = {
            "name": self.name,
            "description": self.description,
            "t_final": self.t_final,
            "robot": robot,
            "payload": _drop_none(asdict(self.payload)),
            "trajectory": _drop_none(asdict(self.trajectory)),
            "controller": _drop_none(asdict(self.controller)),
            "integrator": asdict(self.integrator),
            "output": _drop_none(asdict(self.output)),
        }
        d["payload"] = _listify(d["payload"])
        d["trajectory"] = _listify(d["trajectory"])
        unused = ("waypoints", "durations") if self.trajectory.kind == "cycloid" else ("T", "theta_final")
        for k in unused + (("drive",) if self.trajectory.drive == "controller" else ()):
            d["trajectory"].pop(k, None)
        d["controller"] = _listify(d["controller"])
        if self.trajectory.drive == "prescribed":
            del d["controller"]  # (no controller: the joints follow the path)
        d["output"] = _listify(d["output"])
        if self.cases:
            d["cases"] = [c.to_dict() for c in self.cases]
        return d

    def summary(self) -> str:
        """One line describing the run."""
        r = self.robot
        arm = r.preset or Path(r.urdf).name
        links = [k for k, _ in r.flexible]
        if r.urdf is not None and not r.rigid:
            try:
                links = list(dict.fromkeys(tagged_links(r.urdf) + links))
            except InputError:  # an unreadable file: the checks say why
                pass
        flex = "rigid" if r.rigid or not links else "flexible " + "+".join(links)
        stiff = [k for k, b in r.flexible if b.geometric_stiffening]
        if stiff and not r.rigid:
            flex += " (geometric stiffening on " + "+".join(stiff) + ")"
        if any(r.gravity):
            flex += ", gravity [" + ", ".join(f"{g:g}" for g in r.gravity) + "] m/s^2"
        tr = self.trajectory
        path = (
            f"cycloid T = {tr.T:g} s" if tr.kind == "cycloid" else f"{len(tr.waypoints)} waypoints in {tr.duration:g} s"
        )
        c = self.controller
        law = f"{c.kind} (Omega_c = {c.Omega_c:g}, mu = {c.mu:g})"
        if tr.drive == "prescribed":
            law = "prescribed joint motion (no controller)"
        return (
            f"{self.file_name}: {arm} ({flex}), payload {self.payload.mass:g} kg, {path}, {law}, "
            f"t_final = {self.t_final:g} s"
        )


def _drop_none(d: dict) -> dict:
    return {k: v for k, v in d.items() if v is not None}


def _listify(x):
    if isinstance(x, dict):
        return {k: _listify(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_listify(v) for v in x]
    return x
