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
from flexpin._kernels import closed_loop as cl
from flexpin._kernels import rosenbrock as rb
from flexpin._kernels import warm
from flexpin.experiment import warmup
from flexpin.experiment.cases import _design_gains
from flexpin.sim.closed_loop import _ClosedLoop
from flexpin.sim import precompile
from flexpin.sim.compiled import _DerivativeIO

#: what the closed loop calls of the chain, and what the step side compiles before the step itself
PLANT_SIDE = {"mu_tip_jacobian", "inverse_dynamics", "mass_matrix", "chain_tip_state", "_truth_torque_derivatives"}
STEP_SIDE = {
    "tip_jacobian",
    "_law_output",
    "_law_jacobian",
    "tangent_stiffness",
    "_python_jacobian",
    "tip_rate_jacobians",
    "_chain",
    "project",
    "closed_loop_jacobian",
    "_jacobian",
    "python_law",
    "tip_divergence",
}


@pytest.fixture(scope="module")
def paper():
    arm = flexpin.srms(payload=flexpin.Payload.paper())
    traj = flexpin.CycloidalTrajectory.paper(arm.rigid)
    return arm, flexpin.make_controller("adaptive", arm, traj, _design_gains(None, arm.payload, traj))


def test_the_split_signatures_fit_their_kernels(paper):
    arm, ctrl = paper
    kargs = _ClosedLoop(arm, ctrl).use_compiled(ctrl._law_data())
    x0 = np.zeros(2 * arm.nq + ctrl.n_states)
    io = _DerivativeIO(arm, x0, np.zeros(arm.nq)).io
    plant = warm.plant_side(*kargs, x0)
    step = warm.step_side(*kargs, arm._T_csr, io, x0, np.ones(1))
    assert {f.py_func.__name__ for f, _ in plant} == PLANT_SIDE
    assert {f.py_func.__name__ for f, _ in step} == STEP_SIDE
    for f, sig in plant + step:
        assert len(sig) == len(inspect.signature(f.py_func).parameters), f.py_func.__name__
        assert all(isinstance(t, types.Type) for t in sig)
        # the arrays the kernels create are C-contiguous float64 (a copy, np.zeros, a kernel's output)
        arrays = [t for t in sig if isinstance(t, types.Array)]
        assert arrays and all(t.layout == "C" for t in arrays), (f.py_func.__name__, sig)
    # the flags _chain is called with are literals at its call sites (one specialisation each)
    chain = [sig[-1] for f, sig in step if f.py_func.__name__ == "_chain"]
    assert sorted(t.literal_value for t in chain) == [False, True]


def test_the_split_signatures_are_those_of_the_run(paper):
    """Each signature the split compiles is the one a run of the law uses: after a run, every kernel
    it called holds it (a differing one would be compiled once more in the run)."""
    arm, ctrl = paper
    flexpin.simulate(arm, ctrl, 0.05)  # (steps: a run shorter than half an output interval takes none)
    kargs = _ClosedLoop(arm, ctrl).use_compiled(ctrl._law_data())
    x0 = np.zeros(2 * arm.nq + ctrl.n_states)
    io = _DerivativeIO(arm, x0, np.zeros(arm.nq)).io
    used = set()
    for f, sig in warm.plant_side(*kargs, x0) + warm.step_side(*kargs, arm._T_csr, io, x0, np.ones(1)):
        if f.overloads:  # (the run loads a kernel when it first calls it: not the other laws' kernels)
            used.add(f.py_func.__name__)
            assert sig in f.overloads, (f.py_func.__name__, sig, list(f.overloads))
    # the step loop and the step, each compiled in one process for the other's signature
    end = cl.closed_loop_f(*kargs, 0.0, x0)
    sig = precompile._integrate_types(arm, ctrl, kargs, x0, end)
    assert sig in rb.integrate.overloads, (sig, list(rb.integrate.overloads))
    step = warm.advance_signature(sig)
    assert step in rb._advance.overloads, (step, list(rb._advance.overloads))
    # and the return type integrate's call of the step declares is the step's
    assert rb._advance.overloads[step].signature.return_type == rb._advance_returns(step)
    assert used >= {
        "mu_tip_jacobian",
        "inverse_dynamics",
        "mass_matrix",
        "chain_tip_state",
        "_law_output",
        "_law_jacobian",
        "_jacobian",
    }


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
