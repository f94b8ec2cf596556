"""One run of prescribed joint motion with the files and signals of a controlled run.

:func:`run_prescribed` is what a scenario with ``[trajectory] drive = "prescribed"`` runs: the
joints follow the trajectory's θ(t) exactly (:func:`flexpin.simulate` with ``prescribed=``), the
booms respond, and ``Result.tau`` holds the joint torques the path needs.  ``Result.extra`` has
the signals :func:`~flexpin.experiment.write_case` and the summaries read: ρ_d, ρ̇_d (the rigid
tip path F(θ(t))), tip_error = ρ − ρ_d and tip_rate_error = ρ̇ − ρ̇_d, which with θ ≡ θ_d are the
elastic tip deflection and its rate (also kept as ``tip_deflection``).
"""

from __future__ import annotations

import time

import numpy as np

from ..control.payload_regressor import _wrap_angles
from ..errors import InputError, SingularityError
from ..model.arm import FlexibleArm
from ..model.payload import PARAM_NAMES
from ..sim.result import Result
from ..sim.simulation import simulate
from .cases import _progress_bar, _trajectory_meta

__all__ = ["run_prescribed", "prescribed_signals"]


def run_prescribed(
    arm: FlexibleArm,
    trajectory,
    t_final: float = 30.0,
    *,
    q0=None,
    rtol: float = 1e-6,
    dt_out: float = 0.01,
    progress: bool = False,
    name: str | None = None,
    progress_callback=None,
) -> Result:
    """The arm driven along ``trajectory``'s joint path: boom response and required torques.

    Parameters
    ----------
    arm : FlexibleArm
        The truth model (with or without payload).
    trajectory : CycloidalTrajectory or WaypointTrajectory
        Its ``joint(t)`` is the prescribed θ(t), θ̇(t), θ̈(t); its ``__call__`` the rigid tip path.
    t_final : float
        End of the run (s); the path is held at its end after its duration.
    q0 : array_like (nq,), optional
        Initial coordinates; the joint entries must be θ(0) of the path (q_e = 0 by default).
    rtol, dt_out : float
        Integrator tolerance and output spacing (s).
    progress : bool
        Show a tqdm bar of simulated time.
    name : str, optional
        Name of the run (default ``prescribed``).
    progress_callback : callable, optional
        ``f(t)`` after every integrator step.

    Returns
    -------
    Result
        As :func:`flexpin.simulate` with ``prescribed=``; ``extra`` as the module docstring says;
        ``meta`` has name, drive, arm, payload, trajectory, t_final, rtol, dt_out, wall_s and
        stability.
    """
    if not callable(getattr(trajectory, "joint", None)):
        raise InputError(
            f"trajectory: expected a trajectory with a joint(t) method (e.g. flexpin.CycloidalTrajectory), "
            f"got {type(trajectory).__name__}"
        )
    name = name or "prescribed"
    bar, cb = _progress_bar(progress, float(t_final), name)

    def on_step(t):
        if cb is not None:
            cb(t)
        if progress_callback is not None:
            progress_callback(t)

    pl = arm.payload
    meta = dict(
        name=name,
        drive="prescribed",
        controller=None,
        arm=arm.describe(),
        payload=None if pl is None else dict(zip(PARAM_NAMES, pl.params.tolist())),
        trajectory=_trajectory_meta(trajectory),
        t_final=t_final,
        rtol=rtol,
        dt_out=dt_out,
    )
    t0 = time.perf_counter()
    try:
        res = simulate(
            arm,
            None,
            t_final,
            q0=q0,
            dt_out=dt_out,
            rtol=rtol,
            meta=meta,
            progress=on_step if (cb is not None or progress_callback is not None) else None,
            prescribed=trajectory.joint,
        )
    finally:
        if bar is not None:
            bar.close()
    res.extra.update(prescribed_signals(res, trajectory))
    res.meta["wall_s"] = time.perf_counter() - t0
    res.meta["stability"] = "stable" if res.status == "ok" else "unstable"
    res.meta["diverged_at"] = None if res.status == "ok" else float(res.t_end)
    return res


def prescribed_signals(res: Result, trajectory) -> dict:
    """``Result.extra`` of a prescribed run: rho_d, rho_dot_d, tip_error, tip_rate_error and
    tip_deflection (angle differences wrapped to (−π, π]; NaN rows where ρ_d is at the 3-2-1
    Euler singularity)."""
    m = len(res.t)
    rho_d = np.full((m, 6), np.nan)
    rho_dot_d = np.full((m, 6), np.nan)
    for i, ti in enumerate(res.t):
        try:
            d = trajectory(float(ti))
        except SingularityError:
            continue
        rho_d[i], rho_dot_d[i] = d.rho, d.rho_dot
    e = np.array([_wrap_angles(r) for r in np.asarray(res.tip_pose) - rho_d]).reshape(m, 6)
    ed = (np.asarray(res.tip_velocity) - rho_dot_d).reshape(m, 6)
    return dict(rho_d=rho_d, rho_dot_d=rho_dot_d, tip_error=e, tip_rate_error=ed, tip_deflection=e.copy())
