"""Running a sweep: :func:`sweep` plans and checks every run, executes the missing ones where the
compute is (:mod:`.backends`), writes each finished run's record atomically as it arrives, and
ends with the table and its plots (:mod:`.table`).

The output folder::

    DIR/sweep.json            what was swept (the [sweep] table, the cases, --t-final): --resume checks it
    DIR/runs/<run_id>.json    one record per finished run, written atomically (a complete file or none)
    DIR/runs.parquet, runs.csv  one row per run (:func:`load_sweep`)
    DIR/search.json           a search: the bracket found per case
    DIR/*.png                 the default plots
"""

from __future__ import annotations

import hashlib
import json
import math
import signal
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from ..errors import InputError
from ..scenario import validate as V
from ..scenario.interrupts import interrupt_on_signals
from ..scenario.load import read_scenario_dict, scenario_from_dict
from ..scenario.schema import Scenario
from ..sim.files import atomic_write_text
from .backends import RunLost, make_backend
from .plan import RunPlan, case_dicts, plan_runs
from .search import run_search
from .spec import SweepSpec, parse_sweep
from .table import load_records, write_table

__all__ = ["sweep", "load_sweep_file", "SweepResult", "SweepInterrupted", "SweepIncomplete"]


@dataclass
class SweepResult:
    """What :func:`sweep` did.

    Attributes
    ----------
    out : Path
        The sweep folder.
    table : pandas.DataFrame
        One row per run (also ``out/runs.parquet`` and ``out/runs.csv``).
    ran : list of str
        Run ids executed by this call (the others were on disk already, with ``--resume``).
    search : dict
        A search: per case, the bracket {"stable": value, "unstable": value, ...} found.
    plots : list of Path
    backend : str
    wall_s : float
    """

    out: Path
    table: Any
    ran: list
    search: dict = field(default_factory=dict)
    plots: list = field(default_factory=list)
    backend: str = ""
    wall_s: float = 0.0


class SweepIncomplete(RuntimeError):
    """Some runs did not finish (interrupted, or their workers lost); every finished run is on
    disk and ``--resume`` (``resume=True``) runs only the missing ones.

    Parameters
    ----------
    why : str
        What stopped them.
    result : SweepResult
        The table of the finished runs.
    missing : list of str
        The run ids not finished.

    Attributes
    ----------
    result : SweepResult
        The table of the finished runs.
    missing : list of str
        The run ids not finished.
    """

    def __init__(self, why: str, result: SweepResult, missing: list):
        super().__init__(why)
        self.result, self.missing = result, missing

    def __str__(self) -> str:
        n = len(self.result.table)
        return (
            f"{self.args[0]}: {n} finished run{'s' if n != 1 else ''} kept in {self.result.out}, "
            f"{len(self.missing)} missing; rerun with --resume to run only those"
        )


class SweepInterrupted(SweepIncomplete, KeyboardInterrupt):
    """:func:`sweep` stopped by Ctrl-C or SIGTERM.

    Parameters
    ----------
    signum : int
        The signal.
    result : SweepResult
        The table of the runs finished before it.
    missing : list of str
        The run ids not finished.
    """

    def __init__(self, signum: int, result: SweepResult, missing: list):
        super().__init__(f"interrupted by {signal.Signals(signum).name}", result, missing)
        self.signum = signum


def load_sweep_file(path, runs: int | None = None) -> tuple[Scenario, SweepSpec]:
    """A scenario file with a ``[sweep]`` table (or a packaged name) → (Scenario, SweepSpec).

    Raises
    ------
    InputError
        A file without a ``[sweep]`` table, or any problem of the scenario or of the table.
    """
    d, p = read_scenario_dict(path)
    if "sweep" not in d:
        raise InputError(f"sweep: {p.name} has no [sweep] table (flexpin run runs a plain scenario)")
    raw = d.pop("sweep")
    spec = parse_sweep(raw, runs)
    sc = scenario_from_dict(d, base_dir=p.parent, source=str(p))
    return sc, spec


def _fingerprint(spec: SweepSpec, cases: list) -> str:
    """What --resume must find unchanged (the number of runs may change: the first N keep their seeds)."""
    d = spec.to_dict()
    d.pop("runs", None)
    blob = json.dumps({"sweep": d, "cases": cases}, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()


def _prepare_dir(out: Path, spec: SweepSpec, cases: list, resume: bool, source) -> None:
    V.check_writable_dir(out, "--out")
    meta = out / "sweep.json"
    fp = _fingerprint(spec, cases)
    if meta.exists():
        try:
            old = json.loads(meta.read_text())
        except (OSError, ValueError) as exc:
            raise InputError(f"--out: {meta} is unreadable ({exc}); choose another folder") from exc
        if not resume:
            raise InputError(f"--out: {out} already holds a sweep; give --resume to finish it, or another folder")
        if old.get("fingerprint") != fp:
            raise InputError(
                f"--resume: {out} holds a different sweep (another [sweep] table, scenario or --t-final); "
                f"choose another --out"
            )
        return
    if resume and (out / "runs").is_dir():
        raise InputError(f"--resume: {out} has no sweep.json; it is not a sweep folder")
    atomic_write_text(
        meta,
        json.dumps(
            {"fingerprint": fp, "source": source, "sweep": spec.to_dict(), "cases": [c for c, _ in cases]}, indent=2
        ),
    )


def _record_path(out: Path, run_id: str) -> Path:
    return out / "runs" / f"{run_id}.json"


def _json_row(row: dict) -> str:
    return json.dumps({k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in row.items()})


def sweep(
    scenario,
    out,
    *,
    workers: int | None = None,
    client=None,
    scheduler: str | None = None,
    runs: int | None = None,
    t_final: float | None = None,
    resume: bool = False,
    progress: bool = True,
    plots: bool = True,
    on_run: Callable[[dict], None] | None = None,
) -> SweepResult:
    """Run every run of a sweep scenario and write its table.

    Parameters
    ----------
    scenario : str, Path or (Scenario, SweepSpec)
        A scenario file with a ``[sweep]`` table, a packaged name (``"payload-montecarlo"``,
        ``"payload-boundary"``, ``"boom-stiffness"``), or what :func:`load_sweep_file` returns.
    out : path
        The sweep folder (see the module docstring).
    workers : int, optional
        Local processes (default: every core this process may use; 1 runs in this process).
    client : dask.distributed.Client, optional
        Run on this Dask cluster instead.
    scheduler : str, optional
        Address of a Dask scheduler (``tcp://host:8786``) to connect to.
    runs : int, optional
        Keep the first N draws of a Monte-Carlo (or grid points), with the same seeds.
    t_final : float, optional
        End time of every run (s), overriding the scenario's.
    resume : bool
        Continue the sweep in ``out``: run only the runs without a record there.
    progress : bool
        A progress bar over the runs, with ETA.
    plots : bool
        Write the default plots beside the table.
    on_run : callable, optional
        Called with each finished run's row, after its record is on disk.

    Returns
    -------
    SweepResult

    Raises
    ------
    InputError
        Bad input, before anything runs.
    SweepInterrupted
        Ctrl-C or SIGTERM: the finished runs are on disk and in the table.
    SweepIncomplete
        Runs whose workers were lost; the others are on disk and in the table.
    """
    t0 = time.perf_counter()
    sc, spec = scenario if isinstance(scenario, tuple) else load_sweep_file(scenario, runs)
    if isinstance(scenario, tuple) and runs is not None:
        spec = parse_sweep(spec.to_dict(), runs)
    cases = case_dicts(sc, t_final)
    plans = plan_runs(sc, spec, t_final)
    out = Path(out).expanduser()
    V.check_writable_dir(out, "--out")
    backend = make_backend(workers, client, scheduler)  # a scheduler that cannot be reached: before any file
    try:
        _prepare_dir(out, spec, cases, resume, sc.source)
    except BaseException:
        backend.close()
        raise
    records = load_records(out)
    ran: list[str] = []
    lost: list[str] = []
    state = {"bar": None}
    total = len(plans) if spec.mode != "search" else len(cases) * spec.n_points()

    def finished(plan: RunPlan, row: dict) -> None:
        atomic_write_text(_record_path(out, plan.run_id), _json_row(row))
        records[plan.run_id] = json.loads(_json_row(row))
        ran.append(plan.run_id)
        if state["bar"] is not None:
            state["bar"].set_postfix_str(f"{plan.run_id} {row['verdict']}", refresh=False)
            state["bar"].update(1)
        if on_run is not None:
            on_run(row)

    searches = {}
    try:
        with interrupt_on_signals():
            if progress:
                from tqdm import tqdm

                state["bar"] = tqdm(total=total, unit="run", desc=sc.name, dynamic_ncols=True)
            if spec.mode == "search":
                searches = run_search(backend, spec, cases, sc.source, records, finished, lost, state)
            else:
                todo = [p for p in plans if not (p.run_id in records and p.matches(records[p.run_id]))]
                if state["bar"] is not None:
                    state["bar"].update(len(plans) - len(todo))
                _run_all(backend, todo, finished, lost)
    except KeyboardInterrupt as exc:
        try:
            for plan, row in backend.drain():  # the runs already running end and are kept
                finished(plan, row)
        except KeyboardInterrupt:  # a second Ctrl-C: stop now
            backend.cancel()
        backend.close()
        res = _finish(out, sc, spec, plans, cases, records, ran, searches, backend, t0, plots=False, state=state)
        missing = _missing(spec, plans, records, searches)
        raise SweepInterrupted(getattr(exc, "signum", int(signal.SIGINT)), res, missing) from None
    backend.close()
    res = _finish(out, sc, spec, plans, cases, records, ran, searches, backend, t0, plots=plots, state=state)
    if lost:
        raise SweepIncomplete(f"{len(lost)} run{'s' if len(lost) != 1 else ''} lost with their workers", res, lost)
    return res


def _run_all(backend, todo: list, finished, lost: list) -> None:
    pending = {backend.submit(p): p for p in todo}
    while pending:
        for fut, row in backend.wait(set(pending), 0.25):
            plan = pending.pop(fut)
            if isinstance(row, RunLost):
                lost.append(plan.run_id)
            else:
                finished(plan, row)


def _missing(spec, plans, records, searches) -> list:
    if spec.mode == "search":
        return [] if searches else ["(the search)"]
    return [p.run_id for p in plans if p.run_id not in records]


def _finish(out, sc, spec, plans, cases, records, ran, searches, backend, t0, plots: bool, state) -> SweepResult:
    if state.get("bar") is not None:
        state["bar"].close()
        state["bar"] = None
    if spec.mode == "search":
        order = [r for r in sorted(records.values(), key=lambda r: (r["case"], r["index"]))]
        order = [r for r in order if r["case"] in dict(cases)]
    else:
        order = [records[p.run_id] for p in plans if p.run_id in records]
    table = write_table(out, order)
    figs = []
    if searches:
        atomic_write_text(out / "search.json", json.dumps(searches, indent=2))
    if plots and len(table):
        from .plots import sweep_plots

        figs = sweep_plots(table, spec, out)
    return SweepResult(out, table, ran, searches, figs, backend.name, time.perf_counter() - t0)
