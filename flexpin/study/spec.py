"""The ``[sweep]`` table of a scenario file: grids, Monte-Carlo draws and bisection searches.

A scenario file with a ``[sweep]`` table stands for many runs of its scenario (of each of its
``[[cases]]``, if any), each with some fields changed::

    [sweep]
    mode = "grid"              # "grid" | "montecarlo" | "search"
    seed = 19                  # base seed (montecarlo; recorded for every mode)
    runs = 200                 # montecarlo: number of draws (grid: keep the first N points)

    [[sweep.parameters]]
    field = "payload.mass"     # any numeric scenario field, dotted
    values = [375.0, 750.0]    # grid: the listed values (the grid is the Cartesian product)
    # montecarlo: distribution = "uniform" (low, high) | "normal" (mean, std[, low, high])
    #             | "lognormal" (median, sigma = std of ln x[, low, high]); low/high truncate
    # search (exactly one parameter): low, high, tolerance; extend_low = N: while both ends
    #             have the same verdict, move the low end down (halve it; or by the bracket's
    #             width if it is not > 0), at most N times; extend_high = N likewise upwards
    scale = false              # true: the value multiplies the field's base value (any shape)

Fields are the scenario's own (``payload.mass``, ``controller.mu``, ``controller.Omega_c``,
``t_final``, ``trajectory.T``, ``robot.flexible.link2.EI_y``, ...) and two stiffness
multipliers: ``robot.flexible.<link>.stiffness`` multiplies that link's EI_y, EI_z, EA and GJ,
``robot.stiffness`` those of every flexible link.  ``payload.mass`` changed alone scales the
base payload's first moment and inertia with it (the paper's sweep); when ``payload.first_moment``
or ``payload.inertia`` is a parameter too, each is set on its own, and a draw whose payload is
not a physical body (inertia about the centre of mass not positive definite or violating the
triangle inequality) is drawn again: the Monte-Carlo distribution is the product of the
parameters' distributions conditioned on a physical payload, and each run records how many
draws it took.

Every problem is an :class:`~flexpin.errors.InputError` naming the field
(``sweep.parameters[1].std: ...``), raised by :func:`parse_sweep` before anything runs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from ..errors import InputError
from ..scenario import validate as V

__all__ = ["MODES", "DISTRIBUTIONS", "Distribution", "Parameter", "SweepSpec", "parse_sweep", "run_seed"]

MODES = ("grid", "montecarlo", "search")
DISTRIBUTIONS = ("uniform", "normal", "lognormal")
#: multipliers of a flexible link's stiffnesses (virtual fields)
STIFFNESS_PROPS = ("EI_y", "EI_z", "EA", "GJ")
#: the smallest probability of the truncation interval [low, high] still accepted
MIN_MASS = 1e-9

_SWEEP_KEYS = ("mode", "seed", "runs", "parameters")
_PARAM_KEYS = {
    "grid": ("field", "values", "scale"),
    "montecarlo": ("field", "distribution", "low", "high", "mean", "std", "median", "sigma", "scale"),
    "search": ("field", "low", "high", "tolerance", "scale", "extend_low", "extend_high"),
}
_DIST_KEYS = {
    "uniform": ("low", "high"),
    "normal": ("mean", "std", "low", "high"),
    "lognormal": ("median", "sigma", "low", "high"),
}


def _ndtr(x: float) -> float:
    return 0.5 * math.erfc(-x / math.sqrt(2.0))


def _ndtri(p: float) -> float:
    from scipy.special import ndtri

    return float(ndtri(p))


@dataclass(frozen=True)
class Distribution:
    """A one-dimensional distribution, truncated to [low, high].

    Attributes
    ----------
    kind : "uniform", "normal" or "lognormal"
    low, high : float or None
        Bounds (required for "uniform"); a draw outside them never happens (inverse-CDF sampling
        of the truncated distribution).
    mean, std : float or None
        Of "normal".
    median, sigma : float or None
        Of "lognormal": ln x is normal with mean ln(median) and standard deviation sigma.
    """

    kind: str
    low: float | None = None
    high: float | None = None
    mean: float | None = None
    std: float | None = None
    median: float | None = None
    sigma: float | None = None

    def _cdf(self, x: float) -> float:
        if self.kind == "uniform":
            return (x - self.low) / (self.high - self.low)
        if self.kind == "normal":
            return _ndtr((x - self.mean) / self.std)
        if x <= 0:
            return 0.0
        return _ndtr((math.log(x) - math.log(self.median)) / self.sigma)

    def _ppf(self, p: float) -> float:
        if self.kind == "uniform":
            return self.low + p * (self.high - self.low)
        z = _ndtri(p)
        if self.kind == "normal":
            return self.mean + self.std * z
        return self.median * math.exp(self.sigma * z)

    def interval(self) -> tuple[float, float]:
        """(F(low), F(high)): the probability range the draws are mapped into."""
        a = 0.0 if self.low is None else self._cdf(self.low)
        b = 1.0 if self.high is None else self._cdf(self.high)
        return a, b

    def sample(self, u: float) -> float:
        """The draw for a uniform number ``u`` in [0, 1): the truncated inverse CDF at u."""
        a, b = self.interval()
        x = self._ppf(a + u * (b - a))
        if self.low is not None:
            x = max(x, self.low)
        if self.high is not None:
            x = min(x, self.high)
        return float(x)

    def describe(self) -> str:
        """E.g. ``uniform(0.5, 1.5)`` or ``normal(1, 0.1) in [0.8, 1.2]``."""
        if self.kind == "uniform":
            return f"uniform({self.low:g}, {self.high:g})"
        core = (
            f"normal({self.mean:g}, {self.std:g})"
            if self.kind == "normal"
            else (f"lognormal(median {self.median:g}, sigma {self.sigma:g})")
        )
        if self.low is None and self.high is None:
            return core
        lo = "-inf" if self.low is None else f"{self.low:g}"
        hi = "inf" if self.high is None else f"{self.high:g}"
        return f"{core} in [{lo}, {hi}]"


@dataclass(frozen=True)
class Parameter:
    """One swept field.

    Attributes
    ----------
    field : str
        Dotted scenario field (see the module docstring).
    scale : bool
        The values multiply the field's base value instead of replacing it.
    values : tuple
        Grid values (grid mode).
    distribution : Distribution or None
        Monte-Carlo distribution.
    low, high, tolerance : float or None
        Search bracket and the width at which the bisection stops.
    extend_low, extend_high : int
        Search: how many times the bracket may grow downwards / upwards while both of its ends
        have the same verdict (low first).
    """

    field: str
    scale: bool = False
    values: tuple = ()
    distribution: Distribution | None = None
    low: float | None = None
    high: float | None = None
    tolerance: float | None = None
    extend_low: int = 0
    extend_high: int = 0

    @property
    def column(self) -> str:
        """Name of the table column holding the value given to the run (the factor when ``scale``)."""
        return f"{self.field}:scale" if self.scale else self.field


@dataclass(frozen=True)
class SweepSpec:
    """A parsed ``[sweep]`` table.

    Attributes
    ----------
    mode : "grid", "montecarlo" or "search"
    parameters : tuple of Parameter
    seed : int
        Base seed; run i's seed is derived from (seed, i) (:func:`run_seed`).
    runs : int or None
        Monte-Carlo draws; for a grid, keep only the first ``runs`` points (None: all).
    """

    mode: str
    parameters: tuple
    seed: int = 0
    runs: int | None = None

    @property
    def fields(self) -> tuple[str, ...]:
        """The swept fields, in order."""
        return tuple(p.field for p in self.parameters)

    def n_points(self) -> int:
        """Runs per case: grid points (after ``runs``), draws, or the most a search can take."""
        if self.mode == "grid":
            n = int(np.prod([len(p.values) for p in self.parameters]))
            return n if self.runs is None else min(n, self.runs)
        if self.mode == "montecarlo":
            return int(self.runs)
        p = self.parameters[0]
        return 2 + p.extend_low + p.extend_high + self.search_steps()

    def search_steps(self) -> int:
        """Bisection steps that bring the bracket [low, high] to ``tolerance`` or below."""
        p = self.parameters[0]
        return max(0, math.ceil(math.log2((p.high - p.low) / p.tolerance)))

    def to_dict(self) -> dict:
        """A plain dict of the table (recorded in the sweep folder)."""
        ps = []
        for p in self.parameters:
            d: dict[str, Any] = {"field": p.field, "scale": p.scale}
            if self.mode == "grid":
                d["values"] = list(p.values)
            elif self.mode == "montecarlo":
                dist = p.distribution
                d.update({k: v for k, v in vars(dist).items() if v is not None})
                d["distribution"] = d.pop("kind")
            else:
                d.update(low=p.low, high=p.high, tolerance=p.tolerance)
                d.update({k: getattr(p, k) for k in ("extend_low", "extend_high") if getattr(p, k)})
            ps.append(d)
        out: dict[str, Any] = {"mode": self.mode, "seed": self.seed, "parameters": ps}
        if self.runs is not None:
            out["runs"] = self.runs
        return out


def _num(x, field: str) -> float:
    return V.number(x, field)


def _distribution(d: Mapping, where: str) -> Distribution:
    kind = V.string(d.get("distribution"), f"{where}.distribution", DISTRIBUTIONS) if "distribution" in d else None
    if kind is None:
        raise InputError(f"{where}.distribution: missing; give one of {list(DISTRIBUTIONS)}")
    allowed = ("field", "distribution", "scale") + _DIST_KEYS[kind]
    for k in d:
        if k not in allowed:
            raise InputError(
                f"{where}.{k}: not a parameter of a {kind} distribution (it takes {', '.join(_DIST_KEYS[kind])})"
            )
    kw = {k: _num(d[k], f"{where}.{k}") for k in _DIST_KEYS[kind] if k in d}
    need = {"uniform": ("low", "high"), "normal": ("mean", "std"), "lognormal": ("median", "sigma")}[kind]
    for k in need:
        if k not in kw:
            raise InputError(f"{where}.{k}: missing; a {kind} distribution needs {' and '.join(need)}")
    for k in ("std", "sigma"):
        if k in kw and kw[k] <= 0:
            raise InputError(f"{where}.{k}: must be > 0 (a standard deviation), got {kw[k]:g}")
    if kind == "lognormal" and kw["median"] <= 0:
        raise InputError(f"{where}.median: must be > 0 (a log-normal draw is positive), got {kw['median']:g}")
    lo, hi = kw.get("low"), kw.get("high")
    if lo is not None and hi is not None and not lo < hi:
        raise InputError(f"{where}.high: must be greater than low ({lo:g}), got {hi:g}")
    dist = Distribution(kind, **kw)
    a, b = dist.interval()
    if kind != "uniform" and b - a < MIN_MASS:
        lo_s = "-inf" if lo is None else f"{lo:g}"
        hi_s = "inf" if hi is None else f"{hi:g}"
        raise InputError(
            f"{where}.low: the bounds [{lo_s}, {hi_s}] exclude every draw of {dist.describe().split(' in ')[0]} "
            f"(probability {b - a:.2g} inside them); widen them or move the distribution"
        )
    return dist


def _parameter(d: Any, mode: str, where: str) -> Parameter:
    if not isinstance(d, Mapping):
        raise InputError(f"{where}: expected a table ([[sweep.parameters]]) with a field, got {d!r}")
    d = dict(d)
    if mode != "montecarlo":
        V.check_keys(d, _PARAM_KEYS[mode], where)
    if "field" not in d:
        raise InputError(f"{where}.field: missing; name the scenario field to sweep, e.g. 'payload.mass'")
    fld = V.string(d["field"], f"{where}.field")
    scale = V.boolean(d.get("scale", False), f"{where}.scale")
    if mode == "grid":
        if "values" not in d:
            raise InputError(f"{where}.values: missing; list the values of {fld} to run")
        vals = d["values"]
        if not isinstance(vals, list):
            raise InputError(f"{where}.values: expected a list of values of {fld}, got {vals!r}")
        if not vals:
            raise InputError(f"{where}.values: empty: the grid would have no runs; list at least one value")
        if scale:
            vals = [V.positive(v, f"{where}.values[{i}]") for i, v in enumerate(vals)]
        return Parameter(fld, scale, tuple(vals))
    if mode == "montecarlo":
        return Parameter(fld, scale, distribution=_distribution(d, where))
    for k in ("low", "high", "tolerance"):
        if k not in d:
            raise InputError(f"{where}.{k}: missing; a search needs low, high and tolerance")
    lo, hi = _num(d["low"], f"{where}.low"), _num(d["high"], f"{where}.high")
    tol = V.positive(d["tolerance"], f"{where}.tolerance")
    if not lo < hi:
        raise InputError(f"{where}.high: must be greater than low ({lo:g}), got {hi:g}")
    if tol >= hi - lo:
        raise InputError(f"{where}.tolerance: {tol:g} is not smaller than the bracket high - low = {hi - lo:g}")
    ext = [V.integer(d.get(k, 0), f"{where}.{k}", 0, 20) for k in ("extend_low", "extend_high")]
    return Parameter(fld, scale, low=lo, high=hi, tolerance=tol, extend_low=ext[0], extend_high=ext[1])


def parse_sweep(d: Any, runs: int | None = None) -> SweepSpec:
    """Check a ``[sweep]`` table and return its :class:`SweepSpec`.

    Parameters
    ----------
    d : mapping
        The table as parsed from TOML.
    runs : int, optional
        ``--runs N``: keep the first N draws (Monte-Carlo) or grid points; the seeds stay those
        of the full sweep.

    Raises
    ------
    InputError
        The first problem, naming the field (fields are checked against the scenario by
        :func:`flexpin.study.plan.plan_runs`).
    """
    if not isinstance(d, Mapping):
        raise InputError(f"sweep: expected a table ([sweep]), got {d!r}")
    d = dict(d)
    V.check_keys(d, _SWEEP_KEYS, "sweep")
    if "mode" not in d:
        raise InputError(f"sweep.mode: missing; give one of {list(MODES)}")
    mode = V.string(d["mode"], "sweep.mode", MODES)
    seed = V.integer(d.get("seed", 0), "sweep.seed", 0)
    n = None
    if "runs" in d:
        if mode == "search":
            raise InputError("sweep.runs: not used by a search (its tolerance sets the number of runs)")
        n = _count(d["runs"], "sweep.runs")
    elif mode == "montecarlo" and runs is None:
        raise InputError("sweep.runs: missing; a Monte-Carlo needs the number of draws N > 0")
    if runs is not None:
        if mode == "search":
            raise InputError("--runs: not used by a search (its tolerance sets the number of runs)")
        runs = _count(runs, "--runs")
        n = runs if n is None else min(n, runs)
    ps = d.get("parameters")
    if ps is None:
        raise InputError("sweep.parameters: missing; add at least one [[sweep.parameters]] table with a field")
    if not isinstance(ps, list) or not ps:
        raise InputError("sweep.parameters: expected one or more [[sweep.parameters]] tables")
    params = tuple(_parameter(p, mode, f"sweep.parameters[{i}]") for i, p in enumerate(ps))
    seen = set()
    for i, p in enumerate(params):
        if p.field in seen:
            raise InputError(f"sweep.parameters[{i}].field: {p.field!r} is swept twice")
        seen.add(p.field)
    if mode == "search" and len(params) != 1:
        raise InputError(f"sweep.parameters: a search bisects exactly one field, got {len(params)}")
    return SweepSpec(mode, params, seed, n)


def _count(x, field: str) -> int:
    if isinstance(x, bool) or not isinstance(x, (int, np.integer)) or int(x) <= 0:
        raise InputError(f"{field}: must be a whole number of runs > 0, got {x!r}")
    return int(x)


def run_seed(base_seed: int, index: int) -> int:
    """The seed of run ``index`` of a sweep with base seed ``base_seed``: a 63-bit integer of
    ``numpy.random.SeedSequence(base_seed, spawn_key=(index,))``; the same whatever other runs
    there are (``--runs N`` keeps the first N runs' seeds)."""
    s = np.random.SeedSequence(int(base_seed), spawn_key=(int(index),)).generate_state(2, dtype=np.uint32)
    return int((int(s[0]) << 31) ^ int(s[1]))
