"""Many runs of a scenario: grids, Monte-Carlo draws and bisection searches over its fields
(the ``[sweep]`` table), run locally or on a Dask cluster, and the studies of uncertain payloads.

* :mod:`.spec` — the ``[sweep]`` table: modes, parameters, distributions, seeds;
* :mod:`.plan` — the runs: each one's id, seed, applied values and whole scenario, checked;
* :mod:`.execute` — one run → its row (in whichever process runs it);
* :mod:`.backends` — this process, a local process pool, a Dask cluster;
* :mod:`.sweeping` — :func:`sweep`: records written as runs finish, resume, the table;
* :mod:`.table`, :mod:`.plots` — ``runs.parquet``/``runs.csv``, :func:`load_sweep`, the plots;
* :mod:`.studies`, :mod:`.study_report` — the three studies and their ``report.md``;
* :mod:`.commands` — ``flexpin sweep`` and ``flexpin study``.

This layer sits between the command line and the scenario layer.
"""

from .spec import Distribution, Parameter, SweepSpec, parse_sweep, run_seed
from .plan import RunPlan, plan_runs
from .execute import execute_run
from .sweeping import SweepIncomplete, SweepInterrupted, SweepResult, load_sweep_file, sweep
from .table import load_sweep

__all__ = [
    "Distribution",
    "Parameter",
    "SweepSpec",
    "parse_sweep",
    "run_seed",
    "RunPlan",
    "plan_runs",
    "execute_run",
    "SweepIncomplete",
    "SweepInterrupted",
    "SweepResult",
    "load_sweep_file",
    "sweep",
    "load_sweep",
]
