"""The integrator's default absolute tolerances: an error norm made for undamped stiff structures.

An elastic coordinate q_i oscillating at ω_i with amplitude A has velocity amplitude ω_i A.  A
tolerance of rtol × 1 m/s on its velocity then asks a mode at 2 900 rad/s (the SRMS booms'
stretch) to keep its amplitude error below 3e-10 m — 3 000 times finer than the 1e-6 m asked of
the displacement itself — and the step size follows that undamped sub-nanometre ripple instead of
the motion that matters (issue 17: 14 283 steps for a 20 s open-loop SRMS run at rtol 1e-6).
Weighting the velocity error by 1/ω_i measures both in the same unit, metres of modal amplitude,
as the mode's energy ½ m (v² + ω² q²) does: the velocity tolerance of an elastic coordinate is
rtol × ω_i × 1 m, ω_i its cantilever frequency (never below 1 rad/s).  Joint coordinates, joint
rates and the controller's states keep rtol × 1 (m, rad, m/s, rad/s) and rtol × max(1, |z(0)|).

With the energy norm :func:`flexpin.simulate` also filters the Rosenbrock error estimate e,
measuring (I − hγJ)⁻¹ e (:class:`flexpin.sim.integrators.Rosenbrock`'s ``filter_error``, one more
solve with the step's factors): a component with |hγλ| ≫ 1, which the L-stable method damps
instead of resolving, no longer sets the step size, and a smooth one (|hγλ| ≪ 1) is measured as
before.

The "unit" norm (rtol × 1 m/s for every rate too, and no filter) is kept for runs whose accuracy
is measured in rates of the slow modes: on the paper's closed-loop runs, which are limited by the first bending
modes (≈ 35 rad/s) and not by ripple, the energy norm saves 20–25 % of the steps but moves their
RMS tip figures 5× further from rtol = 1e-9 references (2.7e-4 instead of 4.7e-5 relative on
the fixed-parameter run), so :func:`flexpin.experiment.run_case` keeps the unit norm.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from ..model.arm import FlexibleArm


def coordinate_frequencies(arm: FlexibleArm) -> np.ndarray:
    """ω_i of every coordinate (rad/s): an elastic coordinate's clamped-free (cantilever)
    frequency, 0 for a joint.

    Parameters
    ----------
    arm : FlexibleArm

    Returns
    -------
    ndarray (nq,)
    """
    w = np.zeros(arm.nq)
    for lk in arm.links:
        w[lk.coord_slice] = lk.beam.cantilever_frequencies()
    return w


#: the error norms :func:`default_atol` knows
NORMS = ("energy", "unit")


def default_atol(arm: FlexibleArm, rtol: float, z0: np.ndarray, norm: str = "energy") -> np.ndarray:
    """rtol × the per-state scale of :func:`flexpin.simulate` (module docstring), for x = col{q, v, z}.

    Parameters
    ----------
    arm : FlexibleArm
    rtol : float
    z0 : ndarray
        The controller's initial state.
    norm : {"energy", "unit"}
        "energy": an elastic rate's scale is max(1, ω_i) (m/s); "unit": 1 for every rate.

    Returns
    -------
    ndarray (2 nq + n_z,)
    """
    if norm not in NORMS:
        raise InputError(f"atol: must be a number, an array, or one of {list(NORMS)}; got {norm!r}")
    n = arm.nq
    v_scale = np.maximum(1.0, coordinate_frequencies(arm)) if norm == "energy" else np.ones(n)
    return rtol * np.concatenate([np.ones(n), v_scale, np.maximum(1.0, np.abs(np.asarray(z0, dtype=float)))])
