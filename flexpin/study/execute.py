"""One run of a sweep, where the compute is (this process, a pool worker or a Dask worker):
:func:`execute_run` turns a :class:`~flexpin.study.plan.RunPlan` into its row of the results table.

The row depends only on the plan (the simulation is deterministic), so it is the same bit for bit
whichever worker runs it; only ``wall_s`` and ``cpu_s`` differ.
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np

from ..errors import FlexpinError
from ..experiment.cases import COORDS, run_case
from ..experiment.summary import case_summary
from ..model.payload import PARAM_NAMES
from ..scenario import validate as V
from ..scenario.checks import Prepared, prepare
from .plan import RunPlan

__all__ = ["execute_run", "METRIC_COLUMNS", "VERDICTS"]

VERDICTS = ("stable", "unstable", "failed")
#: the measured columns of a row, in table order (after the run's id, seed and values)
METRIC_COLUMNS = (
    ("verdict", "status", "diverged_at", "t_end")
    + tuple(f"rms_{c}" for c in COORDS)
    + tuple(f"max_{c}" for c in COORDS)
    + tuple(f"rms_dot_{c}" for c in COORDS)
    + ("rms_position", "max_tip_deflection", "n_steps", "wall_s", "cpu_s", "message")
)

# a worker thread runs one simulation at a time: the compiled step loop's call-backs share
# their arrays with the kernel, so two runs must not interleave in one process
_LOCK = threading.Lock()


def _nan_row() -> dict:
    return {c: math.nan for c in METRIC_COLUMNS}


def _applied(sc, plan: RunPlan) -> dict:
    """Values the run's validated scenario really has at the swept fields (read back from it)."""
    out = {}
    d = sc.to_dict()
    for col in plan.values:
        fld = col[: -len(":scale")] if col.endswith(":scale") else col
        parts = fld.split(".")
        if fld == "robot.stiffness" or parts[-1] == "stiffness":
            for link, beam in sc.robot.flexible:
                out[f"robot.flexible.{link}.EI_y"] = float(beam.EI_y)
            continue
        v = d
        for p in parts:
            v = v.get(p) if isinstance(v, dict) else None
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            out[fld] = float(v)
        elif isinstance(v, str):
            out[fld] = v
    return out


def execute_run(plan: RunPlan) -> dict:
    """Run one planned run and return its row.

    Parameters
    ----------
    plan : RunPlan

    Returns
    -------
    dict
        run_id, case, index, seed, attempts, the values given (one column per parameter), the
        values applied (read back from the run's scenario and, for the payload, m_t, c_t, J_t
        from the simulation's own metadata), then :data:`METRIC_COLUMNS`: verdict ("stable",
        "unstable" for a divergence, "failed" for an error), divergence time (NaN when stable),
        RMS and max tip position errors and RMS rate errors per coordinate, RMS position error
        norm, max elastic tip displacement |ρ − F(θ)| (m), integrator steps, wall time and CPU
        time of the run (the two differ on a machine shared with other work).
    """
    t0, c0 = time.perf_counter(), time.process_time()
    row = dict(run_id=plan.run_id, case=plan.case, index=plan.index, seed=plan.seed, attempts=plan.attempts)
    row.update(plan.values)
    row.update(_nan_row())
    with _LOCK:
        try:
            sc = plan.build()
            prep = _prepare(sc, plan)
            row.update(_applied(sc, plan))
            res = _simulate(prep)
        except FlexpinError as exc:
            row.update(verdict="failed", status="failed", message=V.one_line(exc))
            row.update(wall_s=time.perf_counter() - t0, cpu_s=time.process_time() - c0)
            return row
    payload = (res.meta or {}).get("payload") or {}
    row.update({f"applied.{k}": float(payload[k]) for k in PARAM_NAMES if k in payload})
    s = case_summary(res)
    verdict = {"ok": "stable", "diverged": "unstable"}.get(res.status, "failed")
    row.update(
        verdict=verdict,
        status=res.status,
        diverged_at=math.nan if s["diverged_at"] is None else float(s["diverged_at"]),
        t_end=float(res.t_end),
        message=V.one_line(res.message or ""),
        n_steps=int((res.stats or {}).get("n_steps", -1)),
    )
    for key, pre in (("rms_position", "rms_"), ("max_position", "max_"), ("rms_rate", "rms_dot_")):
        for c in COORDS:
            row[pre + c] = float((s.get(key) or {}).get(c, math.nan))
    row["rms_position"] = float(math.sqrt(sum(row[f"rms_{c}"] ** 2 for c in COORDS[:3])))
    dfl = np.asarray((res.extra or {}).get("tip_deflection", np.zeros((0, 6))), dtype=float).reshape(-1, 6)
    dfl = dfl[np.all(np.isfinite(dfl), axis=1)]
    row["max_tip_deflection"] = float(np.linalg.norm(dfl[:, :3], axis=1).max()) if len(dfl) else math.nan
    row["wall_s"] = time.perf_counter() - t0
    row["cpu_s"] = time.process_time() - c0  # this process's CPU time: what the run costs on an idle core
    return row


def _prepare(sc, plan: RunPlan) -> Prepared:
    """The run's arm, payload and trajectory.  The path and gain checks of
    :func:`flexpin.scenario.prepare` (a third of a 30 s run's set-up) are repeated only when a swept
    field can change their outcome: the robot or the trajectory (the planner checked each case's
    first run; the gains are designed again, and checked, by the run itself)."""
    fields = [c.removesuffix(":scale") for c in plan.values]
    if any(f.startswith(("robot.", "trajectory.")) for f in fields):
        return prepare(sc)[0]
    payload = sc.payload.build()
    arm = sc.robot.build(payload)
    return Prepared(sc, arm, payload, sc.trajectory.build(arm.rigid))


def _simulate(prep):
    """:func:`flexpin.experiment.run_case` on a prepared case, as ``flexpin run`` runs it (no
    signal handlers: a pool worker leaves Ctrl-C to the process that owns the sweep)."""
    c = prep.scenario
    ctl = c.controller
    th = np.asarray(prep.trajectory.theta_start, dtype=float)
    extra = {}
    if np.any(th != 0.0):  # the arm starts at rest on the path
        extra["q0"] = np.concatenate([th, np.zeros(prep.arm.nq - th.size)])
    return run_case(
        ctl.kind,
        payload=prep.payload,
        t_final=float(c.t_final),
        arm=prep.arm,
        trajectory=prep.trajectory,
        gains=ctl.gains(),
        a_hat0=None if ctl.a_hat0 is None else np.array(ctl.a_hat0, dtype=float),
        rtol=float(c.integrator.rtol),
        dt_out=float(c.integrator.dt_out),
        name=c.file_name,
        **extra,
    )
