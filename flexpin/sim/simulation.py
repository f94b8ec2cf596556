"""Closed-loop integration of the truth model: :func:`simulate`.

The closed loop is stiff (undamped stretch/torsion modes near 1 100–2 900 rad/s, controller
damping poles near −10⁴ s⁻¹), so the default integrator is the L-stable Rosenbrock method
RODAS4 (:mod:`flexpin.sim.integrators`) with the exact Jacobian of the closed loop
(:mod:`flexpin.sim.closed_loop`; compiled for the built-in laws, :mod:`flexpin.sim.compiled`);
scipy's Radau IIA is available as ``method="radau"``.
"""

from __future__ import annotations

import time

import numpy as np

from .._checks import positive, vector
from .._kernels.layouts import TRUE_JACOBIAN
from ..control.base import Controller, Measurement, TorqueFunction
from ..control.digital import DigitalLoop
from ..errors import FlexpinError, InputError, SingularityError
from ..model.arm import FlexibleArm
from .closed_loop import _ClosedLoop, own_copy
from .compiled import _integrate_compiled
from .integrators import STALL_NEAR_EULER, TABLEAUS, StepControl, start_solver
from .digital import digital_loop, final_sample, held_plant_law, integrate_sampled_python, sampled_outputs
from .python_law import pack_python_law
from .prescribed import simulate_prescribed
from .result import Result
from .run_inputs import (
    check_arm,
    check_atol,
    check_callbacks,
    check_elastic_bound,
    check_max_step,
    check_rtol,
    initial_state,
    output_times,
)
from .tip_output import tip_quaternions
from .tolerances import default_atol


#: what ends a run on the Python path as a failed Result (an InputError is re-raised first): a
#: flexpin error in the law or the plant (the Euler singularity, a law's own SimulationDiverged, a
#: non-finite law output), a singular matrix, a collapsed or stalled step size
_RUN_FAILURES = (np.linalg.LinAlgError, FloatingPointError, FlexpinError)


def _failure(loop: _ClosedLoop, t: float, x: np.ndarray, exc: BaseException) -> str:
    """The message of a run that failed at (t, x) with ``exc``: a flexpin error's own words (the
    law's, or the plant's explained singularity); a numerical failure (a singular matrix) with the
    Euler singularity explained when the run stopped near it."""
    why = None
    if not isinstance(exc, FlexpinError):
        try:
            why = loop.euler_explanation(t, x, STALL_NEAR_EULER)
        except InputError:
            raise
        except FlexpinError:  # (the law raises there: the numerical failure's words then)
            why = None
    return f"integrator failed at t = {t:.6g} s: {why or exc}"


def _as_controller(torque) -> Controller:
    if isinstance(torque, Controller):
        return torque
    if callable(torque):
        return TorqueFunction(torque)
    raise InputError("torque: expected a callable torque(t, q, v) -> tau or a flexpin Controller")


def simulate(
    arm: FlexibleArm,
    torque,
    t_final: float,
    q0=None,
    v0=None,
    dt_out: float = 0.01,
    rtol: float = 1e-6,
    atol: float | np.ndarray | str | None = None,
    max_step: float = np.inf,
    elastic_bound: float | None = None,
    progress=None,
    meta: dict | None = None,
    method: str = "rodas4",
    compiled: bool = True,
    digital: DigitalLoop | None = None,
    control_rate: float | None = None,
    prescribed=None,
) -> Result:
    """Integrate the truth model under a torque law, or along a prescribed joint path.

    Parameters
    ----------
    arm : FlexibleArm
        The truth model.
    torque : callable, Controller or None
        ``torque(t, q, v) -> τ`` (sees the full state), or a :class:`~flexpin.control.base.Controller`
        (sees only the :class:`~flexpin.control.base.Measurement`); None with ``prescribed``.
    t_final : float
        End time (s).
    q0, v0 : array_like, optional
        Initial coordinates and velocities (zero by default).
    dt_out : float
        Spacing of the output samples (s); the integrator chooses its own steps.
    rtol, atol : float
        Integrator tolerances; ``atol`` defaults to ``rtol`` × a per-state scale
        (:func:`flexpin.sim.tolerances.default_atol`): 1 m or rad for coordinates, 1 rad/s for
        joint rates, ω_i × 1 m for the rate of an elastic coordinate with cantilever frequency
        ω_i (an energy norm: undamped high-frequency ripple of sub-nanometre amplitude no longer
        sets the step size), max(1, |z(0)|) for controller states; with it, the Rosenbrock
        methods measure their error estimate after their own damping, (I − hγJ)⁻¹ e
        (``filter_error`` of :class:`~flexpin.sim.integrators.Rosenbrock`), so that ripple the
        L-stable method leaves unresolved does not set the step size either.  ``atol="unit"``
        (or an explicit atol): the estimate itself, and 1 m/s for
        the elastic rates too (what :func:`flexpin.experiment.run_case` uses): about twice the
        steps of a closed loop and a tip closer to the exact motion (20 s of the SRMS under a
        joint PD at rtol 1e-6: 584 steps and 0.07 mm off, against 290 steps and 1.2 mm).
    max_step : float
        Largest step the integrator may take (s).
    elastic_bound : float, optional
        |q_e| above which the run is declared diverged (default: 0.25 × shortest beam length).
    progress : callable, optional
        ``progress(t)`` called as the run advances (e.g. a tqdm update): after every accepted
        step, or on the compiled path after the first step past every t_final/100 of simulated
        time and at the end.
    meta : dict, optional
        Stored in :attr:`Result.meta`.
    method : {"rodas4", "rodas5p", "ros4", "radau"}
        Integrator: RODAS4 (default; :mod:`flexpin.sim.integrators`, linearly implicit, one exact
        Jacobian and LU per step), the Rosenbrock alternatives Rodas5P and ROS4 (measured slower
        on the paper's runs), or scipy's Radau IIA (simplified Newton).
    compiled : bool
        True (default): with a Rosenbrock method, a built-in law (PD, fixed, adaptive — eq. 30 as
        printed too —, :class:`~flexpin.JointPDController` on the cycloidal path, and the
        true-Jacobian diagnostic of :mod:`flexpin.experiment`) and a serial-chain arm, the step
        loop runs compiled (:mod:`flexpin._kernels.closed_loop`, the same arithmetic as the Python
        path); False forces the Python evaluation path.  (Not used with ``prescribed``.)
    prescribed : callable or trajectory, optional
        Prescribed joint motion ``path(t) -> (θ, θ̇, θ̈)`` (arrays over the joints), or an object
        with such a ``joint`` method (e.g. a :class:`~flexpin.CycloidalTrajectory`); ``torque``
        must then be None.  The joints follow the path exactly and only the elastic coordinates
        are integrated, q̈_e = M_ee⁻¹(−M_eθ θ̈ − n_e) (same integrators, tolerances, output
        samples and failure handling); ``Result.tau`` holds the torques the path needs,
        τ = M_θθ θ̈ + M_θe q̈_e + n_θ.  q0, v0 then set only the elastic state: their joint
        entries must be the path's at t = 0.  See :mod:`flexpin.sim.prescribed`.

    digital : DigitalLoop, optional
        Run the law as a digital controller (:mod:`flexpin.control.digital`): sampled at
        ``digital.rate``, its measurement noisy and quantised as the loop says, its torque held
        between samples and saturated at the torque limits.  The law's own states z advance by
        z_{k+1} = z_k + T ż_k.  ``Result.tau`` is the applied (held) torque; ``Result.extra``
        has ``tau_command`` (before saturation), ``saturated`` (per joint and sample) and the
        sample log (``sample_t``, ``sample_tau``).
    control_rate : float, optional
        Shorthand for ``digital=DigitalLoop(rate=control_rate)`` (Hz).

    Returns
    -------
    Result
        With ``status`` "ok", or "diverged"/"failed" and the data up to the last good time.
    """
    if (prescribed is not None or torque is None) and (digital is not None or control_rate is not None):
        raise InputError("digital: a prescribed joint motion has no law to sample; drop digital/control_rate")
    if prescribed is not None or torque is None:  # prescribed joint motion: flexpin.sim.prescribed
        return simulate_prescribed(
            arm,
            prescribed,
            t_final,
            q0,
            v0,
            dt_out,
            rtol,
            atol,
            max_step,
            elastic_bound,
            progress,
            meta,
            method,
            torque=torque,
        )
    arm = check_arm(arm)
    t_final = positive(t_final, "t_final")
    dt_out = positive(dt_out, "dt_out")
    rtol, max_step = check_rtol(rtol), check_max_step(max_step)
    meta = check_callbacks(progress, meta)
    t_out = output_times(t_final, dt_out)
    n = arm.nq
    q0 = np.zeros(n) if q0 is None else vector(q0, n, "q0")
    v0 = np.zeros(n) if v0 is None else vector(v0, n, "v0")
    ctrl = _as_controller(torque)
    z0 = initial_state(ctrl)  # (checked before a digital loop wraps the law)
    digital = digital_loop(digital, control_rate)
    sampled = None
    if digital is not None:  # the plant sees the held torque; the law runs at the samples
        sampled, ctrl = held_plant_law(ctrl, digital, arm.n_joints, n)
        z0 = initial_state(ctrl)  # (the held law's: the sampled law keeps its states itself)
    loop = _ClosedLoop(arm, ctrl)
    x0 = np.concatenate([q0, v0, z0])
    elastic_bound = check_elastic_bound(elastic_bound, arm)
    atol = check_atol(atol, x0.size)
    # the energy norm measures the error estimate after the method's damping (undamped ripple the
    # L-stable method leaves unresolved does not set the step size); the unit norm and an explicit
    # atol measure the estimate itself, as the paper's runs always have
    filter_error = atol is None or (isinstance(atol, str) and atol == "energy")
    if atol is None or isinstance(atol, str):
        atol = default_atol(arm, rtol, z0, "energy" if atol is None else atol)
    xs = [x0]
    status, message = "ok", ""
    wall0 = time.perf_counter()
    fast = compiled and method in TABLEAUS and arm._chain is not None
    law = ctrl._law_data() if fast and sampled is None else None
    if law is not None and law.fcd is not arm._chain and law.kind == TRUE_JACOBIAN:
        law = None  # a truth-side law packed for another arm: called back from the kernels
    python_law = None
    if law is not None:
        kargs = loop.use_compiled(law)
    elif fast:  # any other law: the compiled plant and step loop, the law called back per stage
        python_law = pack_python_law(arm, ctrl, sampled)
        law = python_law.law_data()
        kargs = (arm._chain, np.ascontiguousarray(arm.stiffness), np.ascontiguousarray(arm.damping), law)
    law_raised = False  # (the Python path: the law's own exception ended the run)
    ctl = StepControl(TABLEAUS[method], rtol, atol, max_step, filter_error) if method in TABLEAUS else None
    if sampled is not None and law is None:  # a digital loop on the Python path
        if method not in TABLEAUS:
            raise InputError(f"method: a digital loop integrates with a Rosenbrock method {sorted(TABLEAUS)}")
        X, status, message, t_good, counts = integrate_sampled_python(
            loop, sampled, x0, t_out, t_final, ctl, elastic_bound, progress
        )
        xs = list(X)
    elif law is not None:
        X, status, message, t_good, counts = _integrate_compiled(
            loop, kargs, python_law, x0, t_out, t_final, ctl, elastic_bound, progress
        )
        xs = list(X)
    elif method in TABLEAUS or method == "radau":
        try:  # (the start evaluates the law and its Jacobian at t = 0)
            solver, dense_of = start_solver(loop, x0, t_final, method, rtol, atol, max_step, filter_error)
        except InputError:
            raise
        except _RUN_FAILURES as exc:
            solver, status, message = None, "failed", _failure(loop, 0.0, x0, exc)
            law_raised = isinstance(exc, FlexpinError)
    else:
        raise InputError(f"method: must be one of {sorted(TABLEAUS) + ['radau']}, got {method!r}")
    k = 1
    n_steps = 0
    python_loop = law is None and sampled is None
    if python_loop:
        t_good = 0.0
    while python_loop and solver is not None and k < len(t_out):
        try:
            msg = solver.step()
        except InputError:
            raise  # bad input (e.g. a torque of the wrong shape): an error, not a failed run
        except _RUN_FAILURES as exc:
            status, message = "failed", _failure(loop, solver.t, solver.y, exc)
            law_raised = isinstance(exc, FlexpinError)
            break
        if solver.status == "failed":
            status, message = "failed", f"integrator failed at t = {solver.t:.6g} s: {msg}"
            break
        n_steps += 1
        x = solver.y
        q, v, z = loop.split(x)
        why = None
        if not np.all(np.isfinite(x)):
            why = "state became NaN/inf"
        elif arm.n_modes and np.abs(q[arm.n_joints :]).max() > elastic_bound:
            why = f"elastic coordinate exceeded {elastic_bound:.3g} m"
        elif not isinstance(ctrl, TorqueFunction):
            try:
                why = ctrl.diverged(solver.t, own_copy(loop.measurement_of(solver.t, x)), z.copy())
            except InputError:
                raise
            except FlexpinError as exc:  # (as a law's output: a failed run with its message)
                status, message, law_raised = "failed", _failure(loop, solver.t, x, exc), True
                break
        if why is not None:
            # keep the data up to the last good step: the diverged step contributes no samples
            status, message = "diverged", f"diverged at t = {solver.t:.4g} s: {why}"
            break
        dense = dense_of(solver)
        while k < len(t_out) and t_out[k] <= solver.t + 1e-12:
            xs.append(dense(t_out[k]))
            k += 1
        t_good = solver.t
        if progress is not None:
            progress(solver.t)
        if solver.status == "finished":
            break
    wall = time.perf_counter() - wall0
    # why the step size collapsed: the law's last non-finite output in the failing step, unless
    # the law's own exception ended the run (its message says all)
    note = python_law.nonfinite if python_law is not None else loop.nonfinite
    law_raised = python_law.raised if python_law is not None else law_raised
    if status == "failed" and note is not None and note[0] >= t_good - 1e-12 * max(1.0, t_good) and not law_raised:
        message = f"{message}; {note[1]}"
    X = np.array(xs)
    T = t_out[: len(X)]
    Q, V, Z = X[:, :n], X[:, n : 2 * n], X[:, 2 * n :]
    taus, rhos, rhods = [], [], []
    kernel_samples = law is not None
    if kernel_samples:  # compiled, one call; rows that are not finite are redone below (explained)
        if python_law is None:
            st, sr, srd = loop._ck.sample_outputs(*loop._kargs, np.ascontiguousarray(T), np.ascontiguousarray(X))
        else:  # (the law called back per sample)
            st, sr, srd = python_law.sample_outputs(kargs, T, X)
        good = np.isfinite(st).all(axis=1) & np.isfinite(sr).all(axis=1)
    nj = arm.n_joints
    for i, (ti, qi, vi, zi) in enumerate(zip(T, Q, V, Z)):
        if kernel_samples and good[i]:
            taus.append(st[i])
            rhos.append(sr[i])
            rhods.append(srd[i])
            continue
        # the output samples never stop a run: NaN angles (and torque) where they are undefined
        try:
            rho, rho_dot = arm._tip_state(qi, vi)
        except SingularityError:
            rho, rho_dot = arm._tip_state_at_singularity(qi, vi)
        try:
            # (the law gets arrays of its own: changing them changes nothing of the Result)
            tau = loop._law(ti, qi, vi, zi, Measurement(qi[:nj].copy(), vi[:nj].copy(), rho, rho_dot))[0]
        except InputError:
            raise
        except FlexpinError:
            tau = np.full(nj, np.nan)
        taus.append(tau)
        rhos.append(rho)
        rhods.append(rho_dot)
    extra = {}
    if sampled is not None:  # the zero-order-hold torque and states, the saturation
        final_sample(sampled, loop, T, X, status)
        taus, Z, extra = sampled_outputs(sampled, T)
    rosenbrock = method in TABLEAUS
    if law is not None or sampled is not None:
        stats = dict(
            method=method,
            rtol=rtol,
            n_steps=counts["n_steps"],
            nfev=counts["nfev"],
            njev=counts["njev"],
            nlu=counts["nlu"],
            wall_s=wall,
            compiled=law is not None,
            n_rejected=counts["n_rejected"],
        )
        if sampled is not None:
            stats.update(control_rate=digital.rate, n_samples=len(sampled.log_t))
            meta = dict(meta or {}, digital=digital.to_dict())
    else:
        nlu = solver.stats.nlu if rosenbrock and solver is not None else int(getattr(solver, "nlu", 0))
        stats = dict(
            method=method,
            rtol=rtol,
            n_steps=n_steps,
            nfev=loop.nfev,
            njev=loop.njev,
            nlu=nlu,
            wall_s=wall,
            compiled=law is not None,
        )
        if rosenbrock:
            stats["n_rejected"] = solver.stats.n_rejected if solver is not None else 0
    rho_all = np.array(rhos).reshape(len(T), 6)
    res = Result(
        T,
        Q,
        V,
        Z,
        np.array(taus).reshape(len(T), arm.n_joints),
        rho_all,
        np.array(rhods).reshape(len(T), 6),
        status,
        message,
        float(T[-1]) if status == "ok" else float(t_good),
        stats,
        dict(meta or {}),
        tip_quaternion=tip_quaternions(arm, Q, rho_all),
    )
    res.extra.update(extra)
    return res
