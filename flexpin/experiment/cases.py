"""The paper's numerical example (§4), one case at a time: :func:`run_case` and its files.

* :func:`run_case` — one run of the exact truth model under one of the three μ-tip controllers
  ("pd": â ≡ 0, "fixed": â ≡ a, "adaptive": â(0) = 0), the paper's defaults everywhere: SRMS with
  flexible booms, 15 000 kg payload, the 20 s cycloidal manoeuvre run to 30 s, gains of
  :class:`flexpin.control.PaperGains`.  The result carries the time histories the figures need
  in ``Result.extra`` and a full description in ``Result.meta``.
* :func:`write_case` — ``name.npz`` (every time history) and ``name_errors.csv`` (tip errors).
"""

from __future__ import annotations

import csv
import io
import time
from pathlib import Path

import numpy as np

from ..control.digital import DigitalLoop
from ..control.gains import PaperGains
from ..control.paper_laws import CONTROLLERS, make_controller
from ..control.trajectory import CycloidalTrajectory
from ..errors import InputError
from ..model.payload import PARAM_NAMES, Payload
from ..model.presets import srms
from ..sim.files import atomic_write_text
from ..sim.result import Result, save_result
from ..sim.simulation import simulate

__all__ = [
    "run_case",
    "write_case",
    "case_signals",
    "COORDS",
    "POS_UNITS",
    "RATE_UNITS",
    "PAPER_CLAIMS",
    "PAPER_CASES",
    "SWEEP_MASSES",
    "case_name",
]

#: Names and units of the six tip coordinates ρ = [x y z ψ1 ψ2 ψ3].
COORDS = ("x", "y", "z", "psi1", "psi2", "psi3")
POS_UNITS = ("m", "m", "m", "rad", "rad", "rad")
RATE_UNITS = ("m/s", "m/s", "m/s", "rad/s", "rad/s", "rad/s")

#: Payload masses of the paper's sweep (kg), c_t and J_t scaled linearly.
SWEEP_MASSES = (15000.0, 1500.0, 375.0)

#: What §4 claims, for the side-by-side table of the report.
PAPER_CLAIMS = {
    "fixed_vs_pd": "fixed-parameter RMS position errors at least 10x smaller than PD",
    "adaptive_vs_fixed": "adaptive RMS position errors about 4x smaller than fixed-parameter",
    "estimates": "parameter estimates do not converge to the true values",
    "stable_1500": "adaptive law stable with good tracking at m_t = 1500 kg, errors very similar to 15 000 kg",
    "unstable_375": "adaptive law unstable at m_t = 375 kg (parameter estimates diverge)",
}

_GAIN_KEYS = ("Omega_c", "mu", "Lambda", "K_d", "Gamma", "design_payload_mass")


def case_name(controller: str, payload_mass: float) -> str:
    """File stem of a case, e.g. ``adaptive_1500kg``."""
    return f"{controller}_{payload_mass:g}kg"


#: The runs of :func:`reproduce`: (name, controller, payload mass).
PAPER_CASES = tuple(
    [(case_name(c, 15000.0), c, 15000.0) for c in ("pd", "fixed", "adaptive")]
    + [(case_name("adaptive", m), "adaptive", m) for m in SWEEP_MASSES[1:]]
)


# ============================================================================ one case
def _positive(x, name: str, unit: str, symbol: str) -> float:
    """``x`` as a finite float > 0, or an :class:`InputError` naming ``name`` and its unit."""
    try:
        v = float(x)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name}: expected a number of {unit}, got {x!r}") from exc
    if not (np.isfinite(v) and v > 0):
        raise InputError(f"{name}: must be a finite number > 0 {symbol}, got {x!r}")
    return v


def _resolve_payload(payload, payload_mass) -> Payload | None:
    if payload is not None and not isinstance(payload, Payload):
        raise InputError(f"payload: expected a flexpin.Payload, got {type(payload).__name__}")
    if payload_mass is None:
        return payload
    m = _positive(payload_mass, "payload_mass", "kg", "kg")
    return (payload or Payload.paper()).scaled(m)


def _design_gains(gains: dict | None, payload: Payload, trajectory) -> PaperGains:
    g = dict(gains or {})
    unknown = sorted(set(g) - set(_GAIN_KEYS))
    if unknown:
        raise InputError(f"gains.{unknown[0]}: unknown gain; known gains are {list(_GAIN_KEYS)}")
    design = payload
    dm = g.pop("design_payload_mass", None)
    if dm is not None:
        design = _resolve_payload(payload, dm)
    return PaperGains.design(design, trajectory, **g)


def _tqdm():
    """tqdm's class: the notebook-aware one in Jupyter, else the terminal one (``tqdm.auto``
    imports asyncio: 80 ms against 40 ms)."""
    import sys

    if "ipykernel" in sys.modules:
        from tqdm.auto import tqdm
    else:
        from tqdm import tqdm
    return tqdm


class _DelayedBar:
    """A tqdm bar of simulated time, shown once the run has lasted :attr:`DELAY` s of wall time:
    a run that ends sooner (a 30 s paper run takes ~0.7 s) shows none and does not import tqdm
    (40–80 ms: a tenth of such a run).  Called with the simulated time t."""

    DELAY = 1.0

    def __init__(self, t_final: float, name: str):
        self.t_final, self.name = t_final, name
        self.start = time.perf_counter()
        self.bar = None
        self.shown = 0.0

    def __call__(self, t) -> None:
        t = min(float(t), self.t_final)
        if self.bar is None:
            if time.perf_counter() - self.start < self.DELAY or t >= self.t_final:
                return
            tqdm = _tqdm()
            self.bar = tqdm(
                total=round(self.t_final, 3),
                desc=self.name,
                unit="s",
                leave=True,
                bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.2f}/{total:.2f} s [{elapsed}<{remaining}]",
            )
            self.bar.start_t = self.bar.last_print_t = self.start - time.perf_counter() + self.bar._time()
        if t - self.shown >= 0.01 * self.t_final or t >= self.t_final:
            self.bar.n = round(t, 3)  # set, not accumulate: no rounding drift past the total
            self.bar.refresh()
            self.shown = t

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _progress_bar(enabled: bool, t_final: float, name: str):
    if not enabled:
        return None, None
    bar = _DelayedBar(t_final, name)
    return bar, bar


def run_case(
    controller: str,
    *,
    payload: Payload | None = None,
    payload_mass: float | None = None,
    t_final: float = 30.0,
    arm=None,
    trajectory=None,
    gains: dict | None = None,
    a_hat0=None,
    rtol: float = 1e-6,
    dt_out: float = 0.01,
    progress: bool = False,
    name: str | None = None,
    progress_callback=None,
    q0=None,
    digital: DigitalLoop | None = None,
) -> Result:
    """One run of the paper's example on the exact truth model.

    Parameters
    ----------
    controller : {"pd", "fixed", "adaptive"}
        PD alone (â ≡ 0), fixed parameters (â ≡ a, the true payload), adaptive (â(0) = a_hat0).
    payload : Payload, optional
        The true payload; ``Payload.paper()`` (15 000 kg) by default.
    payload_mass : float, optional
        Scale ``payload`` (or the paper's) linearly to this mass (c_t, J_t ∝ m_t), as the
        paper's sweep does.
    t_final : float
        End of the run (s); 30 s shows the settling after the 20 s manoeuvre.
    arm : FlexibleArm, optional
        The truth model; by default ``flexpin.srms(payload=payload)``.  If given, it carries the
        true payload (``payload`` may then only repeat it).
    trajectory : CycloidalTrajectory, optional
        The prescribed motion; the paper's by default.
    gains : dict, optional
        Overrides of :meth:`flexpin.control.PaperGains.design`: ``Omega_c``, ``mu``, ``Lambda``,
        ``K_d``, ``Gamma``, and ``design_payload_mass`` (design K_d and Γ for the payload scaled to
        this mass instead of the true one; the paper designs with the true payload).
    a_hat0 : array_like (10,), optional
        â(0) of the adaptive law (zero by default).
    rtol, dt_out : float
        Integrator tolerance and output spacing (s).
    progress : bool
        Show a tqdm bar of simulated time.
    name : str, optional
        Name of the run (default e.g. ``adaptive_15000kg``).
    progress_callback : callable, optional
        ``f(t)`` after every integrator step (used by :func:`reproduce`).
    q0 : array_like (nq,), optional
        Initial coordinates (the arm starts at rest there); θ = 0, q_e = 0 by default.  A path
        that starts at θ(0) ≠ 0 needs q0 = col{θ(0), 0} for the arm to start on it.
    digital : DigitalLoop, optional
        Run the law as a digital controller (sampled, held, noisy, saturated; see
        :func:`flexpin.simulate`).

    Returns
    -------
    Result
        ``status`` "ok", "diverged" (the message gives the time and the bound exceeded) or
        "failed".  ``extra`` holds rho_d, rho_dot_d, tip_error, tip_rate_error, rho_tilde_mu,
        s_mu, tip_deflection (ρ − F(θ), the elastic part of the tip pose) and, for the adaptive
        law, a_hat.  ``meta`` has arm (``arm.describe()``), controller, gains, payload,
        trajectory, stability and timing.
    """
    if controller not in CONTROLLERS:
        raise InputError(f"controller: must be one of {sorted(CONTROLLERS)}, got {controller!r}")
    payload = _resolve_payload(payload, payload_mass)
    if arm is None:
        payload = payload or Payload.paper()
        arm = srms(payload=payload)
    else:
        if getattr(arm, "payload", None) is None:
            raise InputError("arm: the truth model carries no payload; the paper's controllers need one")
        if payload is not None and not np.allclose(payload.params, arm.payload.params, rtol=1e-12, atol=1e-9):
            raise InputError("payload: differs from the payload carried by arm; give one or the other")
        payload = arm.payload
    if a_hat0 is not None and controller != "adaptive":
        raise InputError(f"a_hat0: only used by the adaptive controller, not {controller!r}")
    if trajectory is None:
        trajectory = CycloidalTrajectory.paper(arm.rigid)
    t_final = _positive(t_final, "t_final", "seconds", "s")
    g = _design_gains(gains, payload, trajectory)
    ctrl = make_controller(controller, arm, trajectory, g, a_hat0=a_hat0)
    name = name or case_name(controller, payload.mass)
    bar, cb = _progress_bar(progress, t_final, name)

    def on_step(t):
        if cb is not None:
            cb(t)
        if progress_callback is not None:
            progress_callback(t)

    meta = dict(
        name=name,
        controller=controller,
        arm=arm.describe(),
        gains=g.to_dict(),
        payload=dict(zip(PARAM_NAMES, payload.params.tolist())),
        design_payload=dict(zip(PARAM_NAMES, g.a_design.tolist())),
        trajectory=_trajectory_meta(trajectory),
        t_final=t_final,
        rtol=rtol,
        dt_out=dt_out,
        bounds=dict(vars(ctrl.bounds)),
        paper="C. J. Damaren, Adaptive control of flexible manipulators carrying large uncertain "
        "payloads, J. Robotic Systems 13(4), 1996",
    )
    t0 = time.perf_counter()
    try:
        res = simulate(
            arm,
            ctrl,
            t_final,
            q0=q0,
            digital=digital,
            dt_out=dt_out,
            rtol=rtol,
            atol="unit",  # (the paper's runs are measured in tip rates: flexpin.sim.tolerances)
            meta=meta,
            progress=on_step if (cb is not None or progress_callback is not None) else None,
        )
    finally:
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - t0
    res.extra.update(case_signals(res, arm, ctrl))
    res.meta["wall_s"] = wall
    res.meta["stability"] = "stable" if res.status == "ok" else "unstable"
    res.meta["diverged_at"] = None if res.status == "ok" else float(res.t_end)
    return res


def _trajectory_meta(traj) -> dict:
    d = dict(kind=type(traj).__name__)
    for k in ("T", "theta_start", "theta_final"):
        v = getattr(traj, k, None)
        if v is not None:
            d[k] = np.asarray(v).tolist()
    return d


def case_signals(res: Result, arm, ctrl) -> dict:
    """Controller signals of a finished run at its output times (``Result.extra``)."""
    n = arm.n_joints
    keys = ("rho_d", "rho_dot_d", "tip_error", "tip_rate_error", "rho_tilde_mu", "s_mu", "tip_deflection")
    sig = ctrl.signals_many(res.t, res.q[:, :n], res.v[:, :n], res.tip_pose, res.tip_velocity, res.z)
    ex = {k: np.array(sig[i], dtype=float).reshape(len(res.t), 6) for i, k in enumerate(keys)}
    if ctrl.adaptive:
        ex["a_hat"] = np.asarray(res.z, dtype=float).reshape(len(res.t), 10)
    return ex


# ============================================================================ files
def write_case(result: Result, out_dir, name: str) -> dict:
    """Write ``name.npz`` (all time histories and metadata) and ``name_errors.csv``, atomically.

    Parameters
    ----------
    result : Result
        A result of :func:`run_case` (or any result whose ``extra`` has tip_error and
        tip_rate_error).
    out_dir : path
        Folder (created if needed).
    name : str
        File stem.

    Returns
    -------
    dict
        {"npz": path, "csv": path} as strings.
    """
    if not isinstance(name, str) or not name or any(c in name for c in "/\\\0") or name in (".", ".."):
        raise InputError(f"name: must be a plain file stem, got {name!r}")
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError(f"out_dir: {out_dir} exists and is not a folder")
    npz = save_result(result, out_dir / f"{name}.npz")
    e, ed = _errors_of(result)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(
        ["t_s"]
        + [f"e_{c}_{u.replace('/', 'per')}" for c, u in zip(COORDS, POS_UNITS)]
        + [f"e_{c}_dot_{u.replace('/', 'per')}" for c, u in zip(COORDS, RATE_UNITS)]
    )
    row = "%.6g" + ",%.9g" * (e.shape[1] + ed.shape[1]) + "\n"  # (what the writer writes, at half the cost)
    buf.write("".join(row % tuple(r) for r in np.column_stack([np.asarray(result.t, dtype=float), e, ed]).tolist()))
    csvp = atomic_write_text(out_dir / f"{name}_errors.csv", buf.getvalue())
    return {"npz": str(npz), "csv": str(csvp)}


def _errors_of(result: Result) -> tuple[np.ndarray, np.ndarray]:
    ex = result.extra or {}
    if "tip_error" not in ex or "tip_rate_error" not in ex:
        raise InputError("result: has no tip_error/tip_rate_error arrays (not made by flexpin.experiment.run_case)")
    e = np.asarray(ex["tip_error"], dtype=float).reshape(-1, 6)
    ed = np.asarray(ex["tip_rate_error"], dtype=float).reshape(-1, 6)
    return e, ed
