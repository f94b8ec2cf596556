"""A cold cache's compilation in two worker processes at once: the first ``flexpin reproduce``
and ``flexpin compile`` (see :mod:`flexpin.sim.precompile` for the split)."""

from __future__ import annotations

import concurrent.futures as cf
import time

from ..control.paper_laws import make_controller
from ..control.trajectory import CycloidalTrajectory
from ..model.payload import Payload
from ..model.presets import srms
from .cases import _design_gains

__all__ = ["step_loop_cached", "compile_in_two", "compile_kernels"]


def step_loop_cached() -> bool:
    """True when numba's cache holds the step loop (:func:`flexpin._kernels.warm.step_loop_cached`)."""
    from .._kernels.warm import step_loop_cached as cached  # (deferred: `import flexpin` loads no kernels)

    return cached()


#: how long the step loop's process waits for the other's closed loop before compiling it itself (s)
PLANT_WAIT_S = 900.0


def _compile_worker(part: str, plant_cached) -> float:
    """One half of :func:`compile_in_two` (in a worker process): "plant" or "step"; returns its wall
    time.  ``plant_cached`` is a manager's Event: set by the first, awaited by the second."""
    from ..sim import precompile  # (deferred: `import flexpin` loads no kernels)

    t0 = time.perf_counter()
    arm = srms(payload=Payload.paper())
    traj = CycloidalTrajectory.paper(arm.rigid)
    ctrl = make_controller("adaptive", arm, traj, _design_gains(None, arm.payload, traj))
    if part == "plant":
        try:
            precompile.compile_plant(arm, ctrl, plant_cached.set)
        finally:  # (the other half never waits in vain)
            plant_cached.set()
    else:
        precompile.compile_step_loop(arm, ctrl, lambda: plant_cached.wait(PLANT_WAIT_S))
    return time.perf_counter() - t0


def compile_in_two(executor: cf.Executor, manager, wait: bool = True):
    """Compile the kernels of the paper's runs in two of ``executor``'s processes at once.

    Parameters
    ----------
    executor : concurrent.futures.Executor
        With at least two worker processes.
    manager : multiprocessing.managers.SyncManager
        For the Event the two halves share.
    wait : bool
        Wait for both halves (else return their futures at once: the caller may queue other work
        that needs none of the step's kernels, which the first process to finish takes up).

    Returns
    -------
    tuple of float, or of two futures
        The wall times of the two halves (closed loop, step loop), s; with ``wait=False``, the
        futures of these.
    """
    plant_cached = manager.Event()
    plant = executor.submit(_compile_worker, "plant", plant_cached)
    step = executor.submit(_compile_worker, "step", plant_cached)
    if not wait:
        return plant, step
    return plant.result(), step.result()


def compile_kernels() -> tuple[float, float]:
    """Compile the kernels of the paper's runs into numba's cache in two new processes at once
    (what a first ``flexpin reproduce`` compiles; the editable install runs this).

    Returns
    -------
    tuple of float
        The wall times of the two halves (closed loop, step loop), s.
    """
    import multiprocessing as mp

    # fork (Linux) as flexpin.reproduce: the workers inherit the imported modules and sys.path
    ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
    with ctx.Manager() as manager, cf.ProcessPoolExecutor(max_workers=2, mp_context=ctx) as executor:
        return compile_in_two(executor, manager)
