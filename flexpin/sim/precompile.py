"""A cold cache's compilation split between two processes (:mod:`flexpin.experiment.warmup`).

Every kernel is compiled once, for itself (its large callees are called through their addresses,
:mod:`flexpin._kernels.calls`), but typing a call compiles the callee first.  The split follows
:mod:`flexpin._kernels.warm`:

- :func:`compile_plant` compiles the chain's kernels and then the closed loop
  :func:`~flexpin._kernels.closed_loop.closed_loop_f` (the law's kernels it calls are by then in the
  cache, from the other process), says so, and goes on with the step loop ``integrate`` (typing its
  call of the step compiles no step) and the μ-tip signals of the result files;
- :func:`compile_step_loop` compiles the law's kernels, the Jacobian and the step's checks, waits
  for the closed loop, and then compiles the step ``_advance`` (beside the other's ``integrate``)
  and the output sampling.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numba import typeof

from .._kernels import closed_loop as cl
from .._kernels import rosenbrock as rb
from .._kernels.warm import advance_signature, compile_kernels, plant_side, step_side
from ..control.base import Controller
from ..errors import InputError
from ..model.arm import FlexibleArm
from .closed_loop import _ClosedLoop
from .compiled import _DerivativeIO, integrate_arguments, step_constants
from .integrators import TABLEAUS, StepControl

__all__ = ["compile_plant", "compile_step_loop"]


def _packed(arm: FlexibleArm, ctrl: Controller):
    law = ctrl._law_data()
    if law is None:
        raise InputError(f"ctrl: {type(ctrl).__name__} has no packed form; pass a built-in law")
    loop = _ClosedLoop(arm, ctrl)
    kargs = loop.use_compiled(law)
    x0 = np.zeros(2 * arm.nq + int(ctrl.n_states))
    return loop, kargs, x0


def _step_extras(arm: FlexibleArm, ctrl: Controller, x0) -> tuple:
    """(T_csr, the derivative pass's arrays, x0, est_scale): the rest of
    :func:`~flexpin._kernels.warm.step_side`'s arguments, as ``simulate`` passes them."""
    io = _DerivativeIO(arm, x0, np.zeros(arm.nq)).io
    est = getattr(ctrl, "_est_scale", None)
    est_scale = np.ascontiguousarray(est, dtype=float) if est is not None else np.ones(1)
    return arm._T_csr, io, x0, est_scale


def _integrate_types(arm: FlexibleArm, ctrl: Controller, kargs, x0, end) -> tuple:
    """The types of :func:`~flexpin._kernels.rosenbrock.integrate`'s arguments as ``simulate``
    passes them (any Rosenbrock method and tolerances: the types are the same); ``end`` is
    ``closed_loop_f``'s output at x0."""
    ctl = StepControl(TABLEAUS["rodas4"], 1e-6, np.full(x0.size, 1e-6), np.inf)
    consts = step_constants(ctrl, kargs[3], ctl, 1.0, x0)
    io = _DerivativeIO(arm, x0, end[2]).io
    t_out, X, counts = np.zeros(2), np.zeros((2, x0.size)), np.zeros(5, dtype=np.int64)
    args = integrate_arguments(kargs, consts, arm._T_csr, 0.0, x0, end, 1e-4, t_out, 1, X, 1.0, 0, io, 1.0, counts)
    return tuple(typeof(a) for a in args)


def compile_plant(arm: FlexibleArm, ctrl: Controller, plant_done: Callable[[], None] | None = None) -> None:
    """Compile the chain's kernels and the closed loop of ``ctrl`` on ``arm``, then the step loop
    ``integrate`` (its step is the other process's) and the signals.

    Parameters
    ----------
    arm : FlexibleArm
    ctrl : Controller
        A built-in law (one with a packed form; every built-in law compiles the same kernels).
    plant_done : callable, optional
        Called once ``closed_loop_f`` is compiled and cached (the other process waits for it).
    """
    _, kargs, x0 = _packed(arm, ctrl)
    compile_kernels(plant_side(*kargs, x0))
    end = cl.closed_loop_f(*kargs, 0.0, x0.copy())
    if plant_done is not None:
        plant_done()
    rb.integrate.compile(_integrate_types(arm, ctrl, kargs, x0, end))
    if hasattr(ctrl, "signals_many"):
        nj, n = arm.n_joints, arm.nq
        ts, X, six = np.array([0.0, 0.01]), np.stack([x0, x0]), np.zeros((2, 6))
        ctrl.signals_many(ts, X[:, :nj], X[:, n : n + nj], six, six, X[:, 2 * n :])


def compile_step_loop(arm: FlexibleArm, ctrl: Controller, wait_for_plant: Callable[[], object] | None = None) -> None:
    """Compile the law's kernels, the Jacobian and the checks of ``ctrl`` on ``arm``, then (after
    ``wait_for_plant`` returns) the step and the output sampling.

    Parameters
    ----------
    arm : FlexibleArm
    ctrl : Controller
        A built-in law, as for :func:`compile_plant`.
    wait_for_plant : callable, optional
        Blocks until the other process has cached ``closed_loop_f`` (:func:`compile_plant`'s
        ``plant_done``); without it, this process compiles ``closed_loop_f`` too.
    """
    _, kargs, x0 = _packed(arm, ctrl)
    compile_kernels(step_side(*kargs, *_step_extras(arm, ctrl, x0)))
    if wait_for_plant is not None:
        wait_for_plant()
    end = cl.closed_loop_f(*kargs, 0.0, x0.copy())
    rb._advance.compile(advance_signature(_integrate_types(arm, ctrl, kargs, x0, end)))
    cl.sample_outputs(*kargs, np.array([0.0, 0.01]), np.ascontiguousarray(np.stack([x0, x0])))
