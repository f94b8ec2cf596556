"""From a scenario and its :class:`~flexpin.study.spec.SweepSpec` to the runs: each run's id, seed,
the values it applies, and its whole scenario as a TOML-shaped dict, checked before anything runs.

A field is applied to the case's full dict (:meth:`Scenario.to_dict`), so a run's scenario is
validated exactly as a scenario file with those values would be.
"""

from __future__ import annotations

import copy
import difflib
import itertools
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from ..errors import FlexpinError, InputError
from ..model.beam import Beam
from ..scenario import validate as V
from ..scenario.checks import prepare
from ..scenario.load import scenario_from_dict
from ..scenario.schema import ControllerSpec, IntegratorSpec, PayloadSpec, RobotSpec, Scenario, TrajectorySpec
from .spec import STIFFNESS_PROPS, Parameter, SweepSpec, run_seed

__all__ = ["RunPlan", "plan_runs", "search_run", "resolve_field", "apply_values", "MAX_ATTEMPTS"]

#: draws tried for one Monte-Carlo run before its parameters are declared unable to give a physical payload
MAX_ATTEMPTS = 1000

_TABLES = {
    "robot": tuple(f.name for f in fields(RobotSpec) if f.name not in ("flexible", "preset", "urdf")),
    "payload": tuple(f.name for f in fields(PayloadSpec)),
    "trajectory": tuple(f.name for f in fields(TrajectorySpec)),
    "controller": tuple(f.name for f in fields(ControllerSpec)),
    "integrator": tuple(f.name for f in fields(IntegratorSpec)),
}
_BEAM_FIELDS = tuple(f.name for f in fields(Beam))
_PAYLOAD_SHAPE = ("first_moment", "inertia")


@dataclass(frozen=True, eq=False)  # hashed by identity: a pending run is a dict key
class RunPlan:
    """One run of a sweep.

    Attributes
    ----------
    run_id : str
        ``<case>-<index>``, the file stem of its record.
    case : str
        The scenario case (the scenario's name when it has no ``[[cases]]``).
    index : int
        Index of the run within its case (grid point, draw, or search step).
    seed : int
        This run's seed (:func:`~flexpin.study.spec.run_seed` of the base seed and the index).
    values : dict
        Column -> value given (the factor for a ``scale`` parameter).
    scenario : dict
        The run's whole scenario (TOML-shaped).
    attempts : int
        Draws it took to get a physical payload (Monte-Carlo; 1 otherwise).
    source : str or None
        The scenario file.
    """

    run_id: str
    case: str
    index: int
    seed: int
    values: dict
    scenario: dict = field(repr=False)
    attempts: int = 1
    source: str | None = None

    def matches(self, record: dict) -> bool:
        """Whether a record on disk is this run (same seed and values): ``--resume`` keeps it."""
        return record.get("seed") == self.seed and all(record.get(k) == v for k, v in self.values.items())

    def build(self) -> Scenario:
        """The run's validated :class:`Scenario`."""
        return scenario_from_dict(self.scenario, source=self.source)


# ============================================================================ fields
def resolve_field(full: dict, name: str, where: str) -> Any:
    """The base value of field ``name`` in a case's full dict (None if unset); raises an
    :class:`InputError` naming ``where`` for a field that does not exist or cannot be swept."""
    parts = name.split(".")
    top = parts[0]
    if top in ("name", "description", "output", "cases", "sweep", "source"):
        raise InputError(f"{where}: {name!r} cannot be swept (it names or stores runs; it changes no physics)")
    if name == "t_final":
        return full.get("t_final")
    if name == "robot.stiffness":
        if not full["robot"].get("flexible") or full["robot"].get("rigid"):
            raise InputError(f"{where}: robot.stiffness: the arm has no flexible link to stiffen")
        return 1.0
    if top == "robot" and len(parts) >= 2 and parts[1] == "flexible":
        flex = full["robot"].get("flexible") or {}
        if len(parts) != 4:
            raise InputError(
                f"{where}: {name!r}: expected robot.flexible.<link>.<property>, e.g. robot.flexible.link2.EI_y"
            )
        link, prop = parts[2], parts[3]
        if link not in flex:
            close = difflib.get_close_matches(link, list(flex), n=1)
            hint = f"did you mean {close[0]!r}? " if close else ""
            raise InputError(f"{where}: {name!r}: no flexible link {link!r}; {hint}flexible links: {', '.join(flex)}")
        if prop == "stiffness":
            return 1.0
        if prop not in _BEAM_FIELDS:
            _unknown(where, name, prop, _BEAM_FIELDS + ("stiffness",))
        return flex[link].get(prop)
    if top not in _TABLES:
        _unknown(where, name, top, ("t_final",) + tuple(_TABLES))
    if len(parts) != 2:
        raise InputError(f"{where}: {name!r}: expected {top}.<key>, e.g. {top}.{_TABLES[top][0]}")
    if parts[1] not in _TABLES[top]:
        _unknown(where, name, parts[1], _TABLES[top])
    return full.get(top, {}).get(parts[1])


def _unknown(where: str, name: str, key: str, allowed) -> None:
    close = difflib.get_close_matches(key, list(allowed), n=1, cutoff=0.6)
    hint = f"did you mean {close[0]!r}? " if close else ""
    raise InputError(f"{where}: unknown field {name!r}; {hint}allowed: {', '.join(allowed)}")


def _scaled(base: Any, factor: float, where: str, name: str) -> Any:
    if base is None:
        raise InputError(f"{where}.scale: {name} has no base value to multiply (it is computed); give values instead")
    try:
        a = np.asarray(base, dtype=float) * float(factor)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{where}.scale: {name} is not numeric ({base!r}); scale needs a number or array") from exc
    return float(a) if a.ndim == 0 else a.tolist()


def apply_values(full: dict, params: tuple[Parameter, ...], values: list) -> dict:
    """A copy of a case's full dict with each parameter's value applied (see the module docstring
    of :mod:`flexpin.study.spec` for the stiffness multipliers and the payload rule)."""
    d = copy.deepcopy(full)
    touched = set()
    for i, (p, v) in enumerate(zip(params, values)):
        where = f"sweep.parameters[{i}]"
        base = resolve_field(full, p.field, where)
        parts = p.field.split(".")
        if p.field == "robot.stiffness" or (parts[:2] == ["robot", "flexible"] and parts[-1] == "stiffness"):
            f = V.positive(v, f"{where} ({p.field})")
            links = (
                d["robot"]["flexible"] if p.field == "robot.stiffness" else {parts[2]: d["robot"]["flexible"][parts[2]]}
            )
            for beam in links.values():
                for k in STIFFNESS_PROPS:
                    if beam.get(k) is not None:
                        beam[k] = float(beam[k]) * f
            continue
        new = _scaled(base, v, where, p.field) if p.scale else _plain(v)
        if len(parts) == 1:
            d[parts[0]] = new
        elif parts[1] == "flexible":
            d["robot"]["flexible"][parts[2]][parts[3]] = new
        else:
            d.setdefault(parts[0], {})[parts[1]] = new
        if parts[0] == "payload":
            touched.add(parts[1])
    if "mass" in touched and not touched & set(_PAYLOAD_SHAPE):
        s = float(d["payload"]["mass"]) / float(full["payload"]["mass"])
        for k in _PAYLOAD_SHAPE:
            d["payload"][k] = (np.asarray(full["payload"][k], dtype=float) * s).tolist()
    return d


def _plain(v: Any) -> Any:
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, tuple):
        return [_plain(x) for x in v]
    return v


# ============================================================================ the runs
def _case_dicts(scenario: Scenario, t_final: float | None) -> list[tuple[str, dict]]:
    out = []
    for c in scenario.expand():
        d = c.to_dict()
        d.pop("cases", None)
        if t_final is not None:
            d["t_final"] = V.positive(t_final, "--t-final", "s")
        out.append((c.file_name, d))
    return out


def _values_text(params, values) -> str:
    return ", ".join(f"{p.column} = {_short(v)}" for p, v in zip(params, values))


def _short(v) -> str:
    return f"{v:.6g}" if isinstance(v, float) else repr(v)


def _checked(case: str, idx: int, full: dict, spec: SweepSpec, values: list, source) -> tuple[Scenario, dict]:
    """The run's dict, validated as a scenario file with these values would be.  A robot table no
    parameter touches was validated with the case (it is most of the cost: the beams), so the check
    leaves it out; the run itself builds everything (:meth:`RunPlan.build`)."""
    d = apply_values(full, spec.parameters, values)
    d["name"] = _run_id(case, idx)
    check = d
    if not any(p.field.startswith("robot.") for p in spec.parameters):
        check = {k: v for k, v in d.items() if k != "robot"}
    return scenario_from_dict(check, source=source), d


def _run_id(case: str, idx: int) -> str:
    return f"{case}-{idx:04d}"


def _is_payload_error(exc: Exception) -> bool:
    return str(exc).startswith("payload")


def plan_runs(scenario: Scenario, spec: SweepSpec, t_final: float | None = None, check_model: bool = True) -> list:
    """Every run of a grid or Monte-Carlo sweep, checked (a search's runs: :func:`search_run`).

    Parameters
    ----------
    scenario : Scenario
        The base scenario (each of its cases is swept).
    spec : SweepSpec
    t_final : float, optional
        ``--t-final``: the end time of every run.
    check_model : bool
        Also build the arm and check the path of each case's first run
        (:func:`flexpin.scenario.prepare`).

    Returns
    -------
    list of RunPlan
        For a search: the two ends of each case's bracket (the first runs it makes).

    Raises
    ------
    InputError
        An unknown field, a value a scenario does not accept (naming the run), a Monte-Carlo whose
        bounds leave no physical payload.
    """
    plans: list[RunPlan] = []
    for case, full in _case_dicts(scenario, t_final):
        for i, p in enumerate(spec.parameters):
            base = resolve_field(full, p.field, f"sweep.parameters[{i}].field")
            if spec.mode != "grid" and not p.scale and isinstance(base, (list, tuple)):
                raise InputError(
                    f"sweep.parameters[{i}].scale: {p.field} is not one number; a drawn or searched value "
                    f"multiplies it with scale = true"
                )
        if spec.mode == "grid":
            points = itertools.islice(itertools.product(*[p.values for p in spec.parameters]), spec.n_points())
            rows = [(k, list(v), 1, None) for k, v in enumerate(points)]
        elif spec.mode == "montecarlo":
            rows = [(k, *_draw(full, spec, k, case, source=scenario.source)) for k in range(spec.n_points())]
        else:
            p = spec.parameters[0]
            rows = [(0, [p.low], 1, None), (1, [p.high], 1, None)]
            lo, hi = p.low, p.high
            for _ in range(p.extend_low):
                lo = 0.5 * lo if lo > 0 else lo - (hi - lo)
            for _ in range(p.extend_high):
                hi = 2.0 * hi if hi > 0 else hi + (hi - lo)
            for v, side in ((lo, "extend_low"), (hi, "extend_high")):
                try:
                    _checked(case, 0, full, spec, [v], scenario.source)
                except InputError as exc:
                    raise InputError(
                        V.one_line(f"sweep.parameters[0].{side}: the bracket would reach {p.field} = {v:.6g}: {exc}")
                    ) from exc
        for k, vals, attempts, d in rows:
            if d is None:
                try:
                    _, d = _checked(case, k, full, spec, vals, scenario.source)
                except InputError as exc:
                    raise InputError(
                        V.one_line(f"sweep: run {_run_id(case, k)} ({_values_text(spec.parameters, vals)}): {exc}")
                    ) from exc
            plans.append(
                RunPlan(
                    _run_id(case, k),
                    case,
                    k,
                    run_seed(spec.seed, k),
                    {p.column: _plain(v) for p, v in zip(spec.parameters, vals)},
                    d,
                    attempts,
                    scenario.source,
                )
            )
    if check_model:
        firsts = {}
        for pl in plans:
            firsts.setdefault(pl.case, pl)
        for pl in firsts.values():
            try:
                prepare(pl.build())
            except FlexpinError as exc:
                raise type(exc)(V.one_line(f"sweep: run {pl.run_id}: {exc}")) from exc
    return plans


def _draw(full: dict, spec: SweepSpec, k: int, case: str, source) -> tuple[list, int, dict]:
    """The values of Monte-Carlo run k (redrawn while its payload is not a physical body)."""
    rng = np.random.default_rng(run_seed(spec.seed, k))
    last = None
    for attempt in range(1, MAX_ATTEMPTS + 1):
        vals = [p.distribution.sample(float(rng.random())) for p in spec.parameters]
        try:
            _, d = _checked(case, k, full, spec, vals, source)
        except InputError as exc:
            if not _is_payload_error(exc):
                raise InputError(
                    V.one_line(
                        f"sweep: run {_run_id(case, k)} drew {_values_text(spec.parameters, vals)}: {exc} "
                        f"(bound the distribution with low/high)"
                    )
                ) from exc
            last = exc
            continue
        return vals, attempt, d
    raise InputError(
        V.one_line(
            f"sweep.parameters: {MAX_ATTEMPTS} draws in a row of run {_run_id(case, k)} gave no physical payload "
            f"(last: {last}); narrow the ranges of the payload fields"
        )
    )


def search_run(scenario_case: tuple[str, dict], spec: SweepSpec, index: int, value: float, source=None) -> RunPlan:
    """The run of search step ``index`` at ``value`` of the searched field (one case)."""
    case, full = scenario_case
    try:
        _, d = _checked(case, index, full, spec, [value], source)
    except InputError as exc:
        raise InputError(
            V.one_line(f"sweep: run {_run_id(case, index)} ({spec.parameters[0].column} = {value:.6g}): {exc}")
        ) from exc
    return RunPlan(
        _run_id(case, index),
        case,
        index,
        run_seed(spec.seed, index),
        {spec.parameters[0].column: float(value)},
        d,
        1,
        source,
    )


def case_dicts(scenario: Scenario, t_final: float | None = None) -> list[tuple[str, dict]]:
    """(case name, full TOML-shaped dict) of every case of ``scenario`` (``--t-final`` applied)."""
    return _case_dicts(scenario, t_final)
