"""A cold cache's compilation in two processes: the step loop's callees and the two halves."""

from __future__ import annotations

import concurrent.futures as cf
import inspect
import multiprocessing as mp
import time

import numpy as np
import pytest
from numba import types

import flexpin
from flexpin._kernels import warm
from flexpin.experiment import warmup
from flexpin.experiment.cases import _design_gains
from flexpin.sim.closed_loop import _ClosedLoop
from flexpin.sim.compiled import _DerivativeIO

#: what integrate's Jacobian and divergence checks call besides closed_loop_f
STEP_CALLEES = {
    "tangent_stiffness",
    "_python_jacobian",
    "_truth_torque_derivatives",
    "law_jacobian",
    "tip_rate_jacobians",
    "_chain",
    "project",
    "closed_loop_jacobian",
    "python_law",
    "tip_divergence",
}


@pytest.fixture(scope="module")
def paper():
    arm = flexpin.srms(payload=flexpin.Payload.paper())
    traj = flexpin.CycloidalTrajectory.paper(arm.rigid)
    return arm, flexpin.make_controller("adaptive", arm, traj, _design_gains(None, arm.payload, traj))


def test_step_callee_signatures_fit_their_kernels(paper):
    arm, ctrl = paper
    kargs = _ClosedLoop(arm, ctrl).use_compiled(ctrl._law_data())
    x0 = np.zeros(2 * arm.nq + ctrl.n_states)
    io = _DerivativeIO(arm, x0, np.zeros(arm.nq)).io
    sigs = warm.step_callees(*kargs, arm._T_csr, io, x0, np.ones(1))
    assert {f.py_func.__name__ for f, _ in sigs} == STEP_CALLEES
    for f, sig in sigs:
        assert len(sig) == len(inspect.signature(f.py_func).parameters), f.py_func.__name__
        assert all(isinstance(t, types.Type) for t in sig)
        # the arrays integrate creates are C-contiguous float64 (a copy, np.zeros, a kernel's output)
        arrays = [t for t in sig if isinstance(t, types.Array)]
        assert arrays and all(t.layout == "C" for t in arrays), f.py_func.__name__
    # the flags _chain is called with are literals at its call sites (one specialisation each)
    chain = [sig[-1] for f, sig in sigs if f.py_func.__name__ == "_chain"]
    assert sorted(t.literal_value for t in chain) == [False, True]


def _pool():
    ctx = mp.get_context("fork")
    return cf.ProcessPoolExecutor(max_workers=2, mp_context=ctx), ctx.Manager()


def test_the_two_halves_compile_and_leave_the_step_loop_cached():
    ex, mgr = _pool()
    try:
        plant_s, step_s = warmup.compile_in_two(ex, mgr)
    finally:
        ex.shutdown(wait=True)
        mgr.shutdown()
    assert plant_s > 0 and step_s > 0
    assert warmup.step_loop_cached()


def test_a_failed_half_does_not_keep_the_other_waiting(monkeypatch):
    """The closed loop's half sets its event even when it fails: the step loop's half then goes on
    at once (it would otherwise wait PLANT_WAIT_S), and the error reaches the caller."""

    def broken(arm, ctrl, plant_done=None):
        raise RuntimeError("compile_plant failed")

    from flexpin.sim import precompile

    monkeypatch.setattr(precompile, "compile_plant", broken)
    monkeypatch.setattr(warmup, "PLANT_WAIT_S", 600.0)
    ex, mgr = _pool()  # (forked after the patch: the workers have it)
    t0 = time.perf_counter()
    try:
        with pytest.raises(RuntimeError, match="compile_plant failed"):
            warmup.compile_in_two(ex, mgr)
    finally:
        ex.shutdown(wait=True)
        mgr.shutdown()
    assert time.perf_counter() - t0 < 120.0
