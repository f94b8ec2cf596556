"""The plant under a digital controller (:class:`~flexpin.control.digital.SampledLaw`): the
torque held between samples, the law called at t_k = k T.

On the compiled path the kernels' step loop ends every step at the next sample and calls the law
back there (law kind PY_HELD, :mod:`flexpin.sim.python_law`); :func:`integrate_sampled_python` is
the same on the Python evaluation path: one Rosenbrock integration per sample interval.
"""

from __future__ import annotations

import numpy as np

from ..control.base import Controller, TorqueFunction
from ..control.digital import DigitalLoop, SampledLaw
from ..errors import FlexpinError, InputError
from .closed_loop import _ClosedLoop
from .integrators import Rosenbrock, StepControl


def digital_loop(digital, control_rate) -> DigitalLoop | None:
    """The :class:`DigitalLoop` of :func:`flexpin.simulate`'s ``digital`` / ``control_rate``."""
    if digital is None and control_rate is None:
        return None
    if digital is not None and not isinstance(digital, DigitalLoop):
        raise InputError(f"digital: expected a flexpin.DigitalLoop, got {type(digital).__name__}")
    if control_rate is not None:
        rate = DigitalLoop(rate=control_rate).rate
        if digital is not None and digital.rate != rate:
            raise InputError(f"control_rate: {rate:g} Hz differs from digital.rate = {digital.rate:g} Hz; give one")
        if digital is None:
            digital = DigitalLoop(rate=rate)
    return digital


def held_plant_law(ctrl: Controller, loop: DigitalLoop, n_joints: int, n_coords: int):
    """(the :class:`SampledLaw` of ``ctrl``, the held torque as a torque function of the plant).

    The held torque does not depend on the state between samples: its Jacobian is zero."""
    if isinstance(ctrl, TorqueFunction):
        raise InputError(
            "digital: a digital loop samples a Controller's measurement (theta, theta_dot, rho, rho_dot); "
            "a plain torque function of the full state has none: write the law as a flexpin.Controller"
        )
    sampled = SampledLaw(ctrl, loop, n_joints)
    zero = np.zeros((n_joints, n_coords))
    plant_law = TorqueFunction(lambda t, q, v: sampled.tau, jacobian=lambda t, q, v: (zero, zero))
    plant_law.name = getattr(ctrl, "name", "controller")
    return sampled, plant_law


def integrate_sampled_python(
    loop: _ClosedLoop,
    sampled: SampledLaw,
    x0,
    t_out,
    t_final,
    ctl: StepControl,
    elastic_bound,
    progress,
):
    """The Python evaluation path of a digital run: per sample interval [t_k, t_{k+1}], the law's
    sample at t_k, then one Rosenbrock integration of the plant with τ_k held (its step size
    carried over).  Returns (samples X, status, message, last good time, counters) like
    :func:`flexpin.sim.compiled._integrate_compiled`."""
    n, nj = loop.n, loop.nj
    X = [x0]
    k_out, t, x, h = 1, 0.0, x0.copy(), None
    cnt = dict(n_steps=0, nfev=0, njev=0, nlu=0, n_rejected=0)
    status, message, t_good = "ok", "", 0.0
    while t < t_final - 1e-12 * max(1.0, t_final) and k_out < len(t_out):
        try:  # (the measurement too: the tip may be at the Euler singularity)
            sampled.sample(t, loop.measurement(x[:n], x[n : 2 * n]))
        except InputError:
            raise
        except FlexpinError as exc:
            status, message = "failed", f"integrator failed at t = {t:.6g} s: {exc}"
            break
        if sampled.diverged_message is not None:
            status, message = "diverged", f"diverged at t = {t:.4g} s: {sampled.diverged_message}"
            break
        t_next = min(t_final, sampled.sample_time(sampled.k))
        solver = Rosenbrock(
            loop,
            loop.jacobian_and_time_derivative,
            t,
            x,
            t_next,
            rtol=ctl.rtol,
            atol=ctl.atol,
            h0=h,
            max_step=ctl.max_step,
            jac_gives_dfdt=True,
            tableau=ctl.tableau,
            filter_error=ctl.filter_error,
        )
        while solver.status == "running":
            try:
                solver.step()
            except (np.linalg.LinAlgError, FloatingPointError, FlexpinError) as exc:
                status, message = "failed", f"integrator failed at t = {solver.t:.6g} s: {exc}"
                break
            xs = solver.y
            why = None
            if not np.all(np.isfinite(xs)):
                why = "state became NaN/inf"
            elif n > nj and np.abs(xs[nj:n]).max() > elastic_bound:
                why = f"elastic coordinate exceeded {elastic_bound:.3g} m"
            if why is not None:
                status, message = "diverged", f"diverged at t = {solver.t:.4g} s: {why}"
                break
            while k_out < len(t_out) and t_out[k_out] <= solver.t + 1e-12:
                X.append(solver.dense(t_out[k_out]))
                k_out += 1
            t_good = solver.t
        st = solver.stats
        cnt["n_steps"] += st.n_steps - st.n_rejected  # (the solver counts attempts)
        cnt["n_rejected"] += st.n_rejected
        cnt["nfev"] += st.nfev
        cnt["njev"] += st.njev
        cnt["nlu"] += st.nlu
        if status != "ok":
            break
        t, x, h = solver.t, solver.y.copy(), solver.h
        if progress is not None:
            progress(t)
    return np.array(X), status, message, t_good, cnt


def final_sample(sampled: SampledLaw, loop: _ClosedLoop, T: np.ndarray, X: np.ndarray, status: str) -> None:
    """The law's sample at the end of a run that reached a sample time (its command is recorded;
    no motion follows it)."""
    if status != "ok" or not sampled.log_t or len(T) < 2:
        return
    t_end = float(T[-1])
    if t_end < sampled.sample_time(sampled.k) - 1e-9 * sampled.T:
        return
    n = loop.n
    try:
        sampled.sample(sampled.sample_time(sampled.k), loop.measurement(X[-1][:n], X[-1][n : 2 * n]))
    except FlexpinError:  # (the record only: the run itself is over)
        pass


def sampled_outputs(sampled: SampledLaw, T: np.ndarray):
    """(τ applied, Z, extra) at the output times: the held values (zero-order hold), with the
    commanded torque, the saturation flags and the sample log in ``extra``."""
    tau, cmd, z, sat = sampled.held(T)
    extra = dict(
        tau_command=cmd,
        saturated=sat,
        sample_t=np.asarray(sampled.log_t),
        sample_tau=np.asarray(sampled.log_tau, dtype=float).reshape(len(sampled.log_t), sampled.nj),
    )
    return tau, z, extra
