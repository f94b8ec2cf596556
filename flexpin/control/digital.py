"""A law run as a digital controller: sampled at a fixed rate, noisy and quantised sensors,
a zero-order hold and joint torque limits.

The paper's laws are continuous.  A real arm computes its law at t_k = k T (T = 1/rate) from the
measurement it reads then, holds the torque until t_{k+1}, and integrates its own states by a
difference equation.  :class:`DigitalLoop` says how (rate, noise, quantisation, limits);
:class:`SampledLaw` runs any :class:`~flexpin.control.Controller` that way:

    y_k = Q(y(t_k) + n_k)                        sensor noise n_k, quantisation Q
    (τ_k, ż_k) = law.output(t_k, y_k, z_k)
    z_{k+1} = z_k + T ż_k                         (forward Euler of the law's own ż)
    τ(t) = sat(τ_k), t_k ≤ t < t_{k+1}            zero-order hold, |τ_i| ≤ τ_max,i

The plant between samples is integrated by :func:`flexpin.simulate` (``digital=`` or
``control_rate=``), on the compiled path.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError
from .base import Controller, Measurement, controller_output

#: the measured signals noise and quantisation may act on, with their sizes (n = joints)
SIGNALS = ("theta", "theta_dot", "rho", "rho_dot")


def _per_signal(d, what: str, positive: bool) -> dict:
    if d is None:
        return {}
    if not isinstance(d, dict):
        raise InputError(f"digital.{what}: expected a table of signal -> value (signals {list(SIGNALS)}), got {d!r}")
    out = {}
    for k, v in d.items():
        if k not in SIGNALS:
            raise InputError(f"digital.{what}.{k}: unknown signal; the measured signals are {list(SIGNALS)}")
        a = np.atleast_1d(np.asarray(v, dtype=float))
        if a.ndim != 1 or not np.all(np.isfinite(a)):
            raise InputError(f"digital.{what}.{k}: expected a number or a list of numbers, got {v!r}")
        if positive and np.any(a <= 0):
            raise InputError(f"digital.{what}.{k}: must be > 0, got {v!r}")
        if not positive and np.any(a < 0):
            raise InputError(f"digital.{what}.{k}: a standard deviation must be >= 0, got {v!r}")
        out[k] = a
    return out


@dataclass(frozen=True)
class DigitalLoop:
    """How a law is run as a digital controller.

    Attributes
    ----------
    rate : float
        Sampling (and control) rate (Hz).
    noise : dict[str, float or array], optional
        Standard deviation of white Gaussian sensor noise per measured signal ("theta",
        "theta_dot", "rho", "rho_dot"; a number, or one per component), in the signal's units.
    quantization : dict[str, float or array], optional
        Quantisation step (LSB) per measured signal: the law reads LSB · round(y / LSB).
    torque_limit : float or array, optional
        |τ_i| ≤ limit_i (N m); the law's command is saturated, and the saturation recorded.
    seed : int
        Seed of the noise; each signal draws from its own stream (adding noise to one signal does
        not change the draws of another).
    """

    rate: float
    noise: dict = field(default_factory=dict)
    quantization: dict = field(default_factory=dict)
    torque_limit: float | np.ndarray | None = None
    seed: int = 0

    def __post_init__(self):
        try:
            rate = float(self.rate)
        except (TypeError, ValueError):
            raise InputError(f"digital.rate: expected a rate in Hz, got {self.rate!r}") from None
        if not (math.isfinite(rate) and rate > 0):
            raise InputError(f"digital.rate: must be a finite rate > 0 Hz, got {self.rate!r}")
        object.__setattr__(self, "rate", rate)
        object.__setattr__(self, "noise", _per_signal(self.noise, "noise", positive=False))
        object.__setattr__(self, "quantization", _per_signal(self.quantization, "quantization", positive=True))
        if self.torque_limit is not None:
            lim = np.atleast_1d(np.asarray(self.torque_limit, dtype=float))
            if lim.ndim != 1 or not np.all(np.isfinite(lim)) or np.any(lim <= 0):
                raise InputError(f"digital.torque_limit: expected limits > 0 N m, got {self.torque_limit!r}")
            object.__setattr__(self, "torque_limit", lim)
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise InputError(f"digital.seed: expected an integer >= 0, got {self.seed!r}")

    @property
    def period(self) -> float:
        """T = 1/rate (s)."""
        return 1.0 / self.rate

    def to_dict(self) -> dict:
        """The settings as plain data (result files)."""
        lim = self.torque_limit
        return dict(
            rate=self.rate,
            noise={k: v.tolist() for k, v in self.noise.items()},
            quantization={k: v.tolist() for k, v in self.quantization.items()},
            torque_limit=None if lim is None else np.asarray(lim).tolist(),
            seed=int(self.seed),
        )


class SampledLaw:
    """A controller run by a :class:`DigitalLoop`: call :meth:`sample` at t_k = k T.

    Parameters
    ----------
    law : Controller
        The (continuous) law: its :meth:`~Controller.output` is evaluated at the samples only.
    loop : DigitalLoop
    n_joints : int
    z0 : array_like, optional
        The law's initial state (default ``law.initial_state()``).
    """

    def __init__(self, law: Controller, loop: DigitalLoop, n_joints: int, z0=None):
        self.law, self.loop, self.nj = law, loop, int(n_joints)
        self.T = loop.period
        sizes = dict(theta=self.nj, theta_dot=self.nj, rho=6, rho_dot=6)
        for what, d in (("noise", loop.noise), ("quantization", loop.quantization)):
            for k, a in d.items():
                if a.size not in (1, sizes[k]):
                    raise InputError(f"digital.{what}.{k}: expected 1 or {sizes[k]} values, got {a.size}")
        lim = loop.torque_limit
        if lim is not None and lim.size not in (1, self.nj):
            raise InputError(f"digital.torque_limit: expected 1 or {self.nj} limits (one per joint), got {lim.size}")
        self.limit = None if lim is None else np.broadcast_to(lim, (self.nj,)).astype(float)
        streams = np.random.SeedSequence(int(loop.seed)).spawn(len(SIGNALS))
        self._rng = {s: np.random.default_rng(ss) for s, ss in zip(SIGNALS, streams)}
        self.z = np.array(law.initial_state() if z0 is None else z0, dtype=float)
        self.k = 0
        self.tau = np.zeros(self.nj)
        #: the samples: t_k, the commanded τ_k (before saturation), the applied τ_k, z_k
        self.log_t: list[float] = []
        self.log_command: list[np.ndarray] = []
        self.log_tau: list[np.ndarray] = []
        self.log_z: list[np.ndarray] = []
        self.diverged_message: str | None = None

    def sample_time(self, k: int) -> float:
        """t_k = k T (computed, not accumulated: no drift over long runs)."""
        return k * self.T

    def measure(self, y: Measurement) -> Measurement:
        """What the law reads: y + noise, quantised."""
        out = {}
        for s in SIGNALS:
            a = np.array(getattr(y, s), dtype=float)
            std = self.loop.noise.get(s)
            if std is not None:
                a = a + std * self._rng[s].standard_normal(a.size)
            lsb = self.loop.quantization.get(s)
            if lsb is not None:
                a = lsb * np.round(a / lsb)
            out[s] = a
        return Measurement(**out)

    def sample(self, t: float, y: Measurement) -> np.ndarray:
        """The torque held from t = t_k on: the law at the measured y, saturated; advances z.

        Parameters
        ----------
        t : float
            The sample time t_k.
        y : Measurement
            The true measurement at t_k (noise and quantisation are applied here).

        Returns
        -------
        ndarray (n_joints,)
        """
        y_k = self.measure(y)
        z_k = self.z
        # (checked; a sample is no trial point: a NaN or inf output ends the run, naming the law)
        tau, zdot = controller_output(self.law, t, y_k, z_k.copy(), self.nj, z_k.size, finite=True)
        applied = tau if self.limit is None else np.clip(tau, -self.limit, self.limit)
        self.log_t.append(float(t))
        self.log_command.append(tau.copy())
        self.log_tau.append(applied.copy())
        self.log_z.append(z_k.copy())
        self.z = z_k + self.T * zdot
        self.k += 1
        self.tau = applied
        if self.diverged_message is None:
            self.diverged_message = self.law.diverged(t, y_k, z_k)
        return applied

    def held(self, ts) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The zero-order-hold values at times ``ts``: (applied τ, commanded τ, z, saturated),
        each row the last sample at or before that time; NaN (not saturated) before the first
        sample, and everywhere when the law failed at its first sample."""
        tk = np.asarray(self.log_t)
        if tk.size == 0:
            m = np.size(ts)
            nan = np.full((m, self.nj), np.nan)
            return nan, nan.copy(), np.full((m, self.z.size), np.nan), np.zeros((m, self.nj), dtype=bool)
        idx = np.clip(np.searchsorted(tk, np.asarray(ts) + 1e-12, side="right") - 1, 0, len(tk) - 1)
        tau = np.asarray(self.log_tau)[idx]
        cmd = np.asarray(self.log_command)[idx]
        z = np.asarray(self.log_z).reshape(len(tk), -1)[idx]
        return tau, cmd, z, tau != cmd
