"""Running a scenario (each case of a sweep in turn) and writing its files; interrupted runs
leave complete files or none."""

from __future__ import annotations

import signal
import time
from pathlib import Path
from typing import Mapping

import numpy as np

from ..sim.result import save_result
from .interrupts import Interrupted, deferred_interrupts, interrupt_on_signals
from ..experiment import cases
from ..experiment.prescribed_case import run_prescribed
from .checks import Prepared, _initial_q, check_scenario, output_dir
from .schema import OUTPUT_FILES, Scenario


# ============================================================================ running
class RunInterrupted(Interrupted):
    """:func:`run` was stopped by Ctrl-C or SIGTERM.

    Parameters
    ----------
    signum : int
        The signal.
    case : str
        The case that was running.
    written : list of Path
        Complete files on disk.
    results : list of Result
        The results completed before the interruption.
    during_write : bool
        True when the signal came while this case's files were written (they are complete).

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
        sig = signal.Signals(self.signum).name
        if self.during_write:
            what = f"interrupted by {sig} after the files of case {self.case!r} were written"
        else:
            what = f"interrupted by {sig} while running case {self.case!r}: no file written for it"
        files = f"; complete files: {', '.join(str(p) for p in self.written)}" if self.written else "; no files written"
        return what + files


def write_outputs(result, out_dir, name: str, files=OUTPUT_FILES) -> list[Path]:
    """Write one run's files atomically; returns the files written.

    ``npz`` alone: :func:`flexpin.sim.result.save_result`; with ``csv``:
    :func:`flexpin.experiment.write_case` (``name.npz`` + ``name_errors.csv``).
    """
    out_dir = Path(out_dir)
    if "csv" in files:
        written = cases.write_case(result, out_dir, name)
        paths = [
            Path(v)
            for v in (written.values() if isinstance(written, Mapping) else written or [])
            if isinstance(v, (str, Path))
        ]
        return paths or sorted(out_dir.glob(f"{name}*"))
    return [save_result(result, out_dir / f"{name}.npz")]


def run(scenario: Scenario, *, out=None, progress: bool = False, prepared: list[Prepared] | None = None):
    """Run a scenario (every case of a sweep) through :func:`flexpin.experiment.run_case`, or
    :func:`flexpin.experiment.prescribed_case.run_prescribed` for ``trajectory.drive = "prescribed"``.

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
                if ctl.digital is not None:
                    extra["digital"] = ctl.digital_loop()
                if c.trajectory.drive == "prescribed":  # the joints follow the path: no controller
                    res = run_prescribed(
                        prep.arm,
                        prep.trajectory,
                        float(c.t_final),
                        rtol=float(c.integrator.rtol),
                        dt_out=float(c.integrator.dt_out),
                        progress=progress,
                        name=c.file_name,
                        **extra,
                    )
                else:
                    res = cases.run_case(
                        ctl.kind,
                        payload=prep.payload,
                        t_final=float(c.t_final),
                        arm=prep.arm,
                        trajectory=prep.trajectory,
                        gains=ctl.gains(),
                        a_hat0=a0,
                        rtol=float(c.integrator.rtol),
                        dt_out=float(c.integrator.dt_out),
                        progress=progress,
                        name=c.file_name,
                        **extra,
                    )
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
        # a signal that arrives while files are written is held until they are complete
        # (deferred_interrupts), so `writing` here means "this case's files are on disk"
        signum = getattr(exc, "signum", int(signal.SIGINT))
        if writing:
            results.append(res)
        raise RunInterrupted(signum, current, written, results, writing) from None
    return results if scenario.cases else results[0]
