"""A cold cache's compilation split between two processes (:mod:`flexpin.experiment.warmup`).

In one process a first :func:`~flexpin.sim.simulation.simulate` compiles, one after the other,
the closed loop :func:`~flexpin._kernels.closed_loop.closed_loop_f` (about 65 s on the 2-core
machine), the step loop :func:`~flexpin._kernels.rosenbrock.integrate` with the Jacobian's callees
(about 85 s) and the output sampling (10 s).  Split in two:

- :func:`compile_plant` compiles ``closed_loop_f`` (as ``simulate`` calls it first) and the
  law's Jacobian, then the output sampling and the μ-tip signals of the result files;
- :func:`compile_step_loop` meanwhile compiles the step loop's callees
  (:func:`flexpin._kernels.warm.compile_step_callees`) but the law's Jacobian, waits for the
  other half, and then compiles ``integrate`` alone, by a 1 ms run that loads the rest from
  numba's cache.

Measured on the 2-core machine (a cold cache, the paper's adaptive law): the first half's
closed loop and law Jacobian were cached after 69 s, the second half's ``integrate`` after 105 s,
and the first ``flexpin reproduce`` took 119 s in all, against 170 s with both workers compiling
everything side by side.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .._kernels import closed_loop as cl
from .._kernels.warm import compile_step_callees
from ..control.base import Controller
from ..errors import InputError
from ..model.arm import FlexibleArm
from .closed_loop import _ClosedLoop
from .compiled import _DerivativeIO
from .simulation import simulate

__all__ = ["compile_plant", "compile_step_loop"]


def _packed(arm: FlexibleArm, ctrl: Controller):
    law = ctrl._law_data()
    if law is None:
        raise InputError(f"ctrl: {type(ctrl).__name__} has no packed form; pass a built-in law")
    loop = _ClosedLoop(arm, ctrl)
    kargs = loop.use_compiled(law)
    x0 = np.zeros(2 * arm.nq + int(ctrl.n_states))
    return loop, kargs, x0


#: the step loop's callees :func:`compile_plant` compiles, after closed_loop_f (load balance: the
#: other half compiles law_output's callees, which closed_loop_f then loads)
PLANT_SIDE = ("law_jacobian",)


def _step_extras(arm: FlexibleArm, ctrl: Controller, x0) -> tuple:
    """(T_csr, the derivative pass's arrays, x0, est_scale): the rest of
    :func:`~flexpin._kernels.warm.step_callees`'s arguments, as ``simulate`` passes them."""
    io = _DerivativeIO(arm, x0, np.zeros(arm.nq)).io
    est = getattr(ctrl, "_est_scale", None)
    est_scale = np.ascontiguousarray(est, dtype=float) if est is not None else np.ones(1)
    return arm._T_csr, io, x0, est_scale


def compile_plant(arm: FlexibleArm, ctrl: Controller, plant_done: Callable[[], None] | None = None) -> None:
    """Compile the closed loop of ``ctrl`` on ``arm`` and the law's Jacobian, then the output
    sampling and the signals.

    Parameters
    ----------
    arm : FlexibleArm
    ctrl : Controller
        A built-in law (one with a packed form; every built-in law compiles the same kernels).
    plant_done : callable, optional
        Called once ``closed_loop_f`` and the law's Jacobian are compiled and cached (the other
        process waits for it).
    """
    _, kargs, x0 = _packed(arm, ctrl)
    cl.closed_loop_f(*kargs, 0.0, x0.copy())
    compile_step_callees(*kargs, *_step_extras(arm, ctrl, x0), names=PLANT_SIDE)
    if plant_done is not None:
        plant_done()
    ts = np.array([0.0, 0.01])
    cl.sample_outputs(*kargs, ts, np.ascontiguousarray(np.stack([x0, x0])))
    if hasattr(ctrl, "signals_many"):
        nj, n = arm.n_joints, arm.nq
        X = np.stack([x0, x0])
        six = np.zeros((2, 6))
        ctrl.signals_many(ts, X[:, :nj], X[:, n : n + nj], six, six, X[:, 2 * n :])


def compile_step_loop(arm: FlexibleArm, ctrl: Controller, wait_for_plant: Callable[[], object] | None = None) -> None:
    """Compile the step loop of ``ctrl`` on ``arm``: its callees, then (after ``wait_for_plant``
    returns) ``integrate`` itself.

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
    compile_step_callees(*kargs, *_step_extras(arm, ctrl, x0), skip=PLANT_SIDE)
    if wait_for_plant is not None:
        wait_for_plant()
    simulate(arm, ctrl, 1e-3)
