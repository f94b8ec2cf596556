"""The checks of a run's arguments (:func:`flexpin.simulate`, :func:`~flexpin.sim.prescribed.simulate_prescribed`).

Every argument is checked before anything is packed for the kernels or integrated, so that a bad
one is an :class:`~flexpin.errors.InputError` naming the field and the fix — not a numpy
traceback, a run that integrates backwards, a silent NaN, or (for a controller state of the wrong
length handed to the compiled kernels) a corrupted heap.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from ..control.base import Controller
from ..errors import InputError
from ..model.arm import FlexibleArm
from .tolerances import NORMS

#: Most output samples one run keeps (t_final / dt_out + 1): 10 million samples of the SRMS state
#: and outputs are ~5 GB in memory; a run beyond it is an InputError asking for a larger dt_out.
MAX_OUTPUT_SAMPLES = 10_000_000

#: rtol must lie in (0, RTOL_MAX] (the same bound as a scenario file's ``integrator.rtol``).
RTOL_MAX = 0.1


def check_arm(arm) -> FlexibleArm:
    """``arm`` if it is a :class:`~flexpin.FlexibleArm`, else an InputError."""
    if not isinstance(arm, FlexibleArm):
        raise InputError(
            f"arm: expected a flexpin.FlexibleArm (e.g. flexpin.srms()), got {type(arm).__name__} {arm!r:.60}"
        )
    return arm


def _number(x, name: str) -> float:
    if isinstance(x, (bool, np.bool_)) or not isinstance(x, (int, float, np.integer, np.floating)):
        raise InputError(f"{name}: expected a number, got {type(x).__name__} {x!r:.60}")
    return float(x)


def check_rtol(rtol) -> float:
    """rtol as a float in (0, :data:`RTOL_MAX`]."""
    r = _number(rtol, "rtol")
    if not (0.0 < r <= RTOL_MAX):  # (False for NaN too)
        raise InputError(f"rtol: must lie in (0, {RTOL_MAX}], got {rtol!r} (the default is 1e-6)")
    return r


def check_max_step(max_step) -> float:
    """max_step as a float > 0 (inf: no limit)."""
    h = _number(max_step, "max_step")
    if not h > 0.0:  # (False for NaN too)
        raise InputError(f"max_step: must be > 0 (np.inf for no limit), got {max_step!r}")
    return h


def check_elastic_bound(elastic_bound, arm: FlexibleArm) -> float:
    """The elastic-coordinate bound of the divergence check: 0.25 × the shortest beam by default."""
    if elastic_bound is None:
        return 0.25 * min([lk.beam.length for lk in arm.links], default=1.0)
    b = _number(elastic_bound, "elastic_bound")
    if not (b > 0.0 and math.isfinite(b)):
        raise InputError(
            f"elastic_bound: must be a finite number > 0 (m), got {elastic_bound!r} (None: 0.25 x the shortest beam)"
        )
    return b


def check_atol(atol, n_state: int):
    """atol as :func:`flexpin.simulate` takes it: None, one of the norms' names, a number > 0 or
    ``n_state`` numbers > 0 (returned as an array of that length; a zero would divide the error
    of a state at zero by zero)."""
    if atol is None:
        return None
    if isinstance(atol, str):
        if atol not in NORMS:
            raise InputError(f"atol: must be a number, an array, None or one of {list(NORMS)}; got {atol!r}")
        return atol
    try:
        a = np.asarray(atol, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"atol: expected a number or {n_state} numbers, got {atol!r:.60}") from exc
    if a.ndim == 0:
        a = np.full(n_state, float(a))
    if a.shape != (n_state,):
        raise InputError(
            f"atol: expected a number or {n_state} numbers (one per state q, q_dot, z), got shape {a.shape}"
        )
    if not (np.all(np.isfinite(a)) and np.all(a > 0.0)):
        raise InputError("atol: every entry must be a finite number > 0 (None: the default, rtol x the state's scale)")
    return a


def check_callbacks(progress, meta):
    """``progress`` (None or a callable) and ``meta`` (None or a mapping, returned as a dict)."""
    if progress is not None and not callable(progress):
        raise InputError(f"progress: expected None or a callable progress(t), got {type(progress).__name__}")
    if meta is not None and not isinstance(meta, Mapping):
        raise InputError(f"meta: expected None or a dict, got {type(meta).__name__}")
    return None if meta is None else dict(meta)


def output_count(t_final: float, dt_out: float, field: str = "dt_out") -> int:
    """The number of samples 0, dt_out, 2 dt_out, … up to t_final (t_final itself not counted).

    Raises
    ------
    InputError
        Naming ``field``, when that is more than :data:`MAX_OUTPUT_SAMPLES` samples.
    """
    count = t_final / dt_out + 1.0
    if not count <= MAX_OUTPUT_SAMPLES:
        raise InputError(
            f"{field}: t_final / dt_out = {t_final:.6g} / {dt_out:.6g} s asks for {count:.3g} output samples, more "
            f"than the {MAX_OUTPUT_SAMPLES:,} a run keeps; raise dt_out (or split the run)"
        )
    return math.floor(t_final / dt_out + 1e-9) + 1


def output_times(t_final: float, dt_out: float) -> np.ndarray:
    """The output samples 0, dt_out, 2 dt_out, … and t_final itself (also when t_final is not a
    multiple of dt_out: the last interval is then shorter).

    Raises
    ------
    InputError
        When that is more than :data:`MAX_OUTPUT_SAMPLES` samples.
    """
    count = output_count(t_final, dt_out)
    t_out = np.arange(count, dtype=float) * dt_out
    t_out = t_out[t_out <= t_final * (1.0 + 1e-12)]
    if len(t_out) > 1 and t_final - t_out[-1] <= 1e-6 * dt_out:
        t_out[-1] = t_final  # (dt_out divides t_final, up to rounding: its last sample is t_final)
    else:
        t_out = np.append(t_out, t_final)
    return t_out


def initial_state(ctrl: Controller) -> np.ndarray:
    """``ctrl.initial_state()`` checked against ``ctrl.n_states``: a finite float vector of that length."""
    who = f"controller {type(ctrl).__name__}"
    nz = ctrl.n_states
    if isinstance(nz, (bool, np.bool_)) or not isinstance(nz, (int, np.integer)) or nz < 0:
        raise InputError(f"{who}: n_states must be an integer >= 0, got {nz!r}")
    z0 = ctrl.initial_state()
    try:
        a = np.array(z0, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{who}: initial_state() must return {nz} numbers, got {z0!r:.60}") from exc
    if a.shape != (nz,):
        raise InputError(
            f"{who}: initial_state() returned shape {a.shape}; expected ({nz},), one entry per state (n_states = {nz})"
        )
    if not np.all(np.isfinite(a)):
        raise InputError(f"{who}: initial_state() contains NaN or inf: {a}")
    return a
