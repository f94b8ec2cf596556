"""Checks of user input that come before a run: raw scenario fields, the prescribed path, the
environment (output folder, viewer port).

Every check raises :class:`~flexpin.errors.InputError` (or
:class:`~flexpin.errors.SingularityError`) with a one-line message that starts with the
offending field, e.g. ``controller.mu: must be in [0, 1), got 1.2``.  Nothing here writes a
file: the output-folder check probes with a temporary file that it removes again.
"""

from __future__ import annotations

import difflib
import errno
import math
import os
import socket
import tempfile
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np

from ..errors import InputError, SingularityError

#: σ_min/σ_max of the (length-scaled) body Jacobian below which the arm is kinematically singular.
SINGULAR_RATIO = 1e-3
#: cos ψ2 below which the tip orientation is at the 3-2-1 Euler singularity |ψ2| = π/2.
EULER_COS_MIN = 1e-3
#: Samples per second of prescribed motion (and at least this many in all) for the path checks.
PATH_SAMPLES_PER_S = 20
PATH_SAMPLES_MIN = 201


# ============================================================================ raw fields
def one_line(msg: str) -> str:
    """``msg`` with every run of whitespace (newlines included) collapsed to one space."""
    return " ".join(str(msg).split())


def check_keys(table: Mapping[str, Any], allowed: Iterable[str], where: str) -> None:
    """Raise on the first key of ``table`` not in ``allowed``, suggesting the closest one.

    Parameters
    ----------
    table : mapping
        A TOML table.
    allowed : iterable of str
        The keys this table may have.
    where : str
        Dotted name of the table ("" for the top level), used in the message.
    """
    allowed = list(allowed)
    for key in table:
        if key in allowed:
            continue
        field = f"{where}.{key}" if where else key
        lower = {a.lower(): a for a in allowed}
        close = difflib.get_close_matches(key.lower(), list(lower), n=1, cutoff=0.6)
        hint = f"did you mean {lower[close[0]]!r}? " if close else ""
        raise InputError(f"{field}: unknown key; {hint}allowed here: {', '.join(sorted(allowed))}")


def check_finite(obj: Any, where: str = "") -> None:
    """Raise on the first NaN or infinity anywhere in a nested dict/list of TOML values."""
    if isinstance(obj, Mapping):
        for k, v in obj.items():
            check_finite(v, f"{where}.{k}" if where else str(k))
    elif isinstance(obj, (list, tuple)):
        for i, v in enumerate(obj):
            check_finite(v, f"{where}[{i}]")
    elif isinstance(obj, float) and not math.isfinite(obj):
        raise InputError(f"{where}: {obj!r} is not allowed: every number must be finite")


def number(x: Any, field: str) -> float:
    """``x`` as a finite float (TOML integer or float; booleans and strings are refused)."""
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        raise InputError(f"{field}: expected a number, got {x!r}")
    v = float(x)
    if not math.isfinite(v):
        raise InputError(f"{field}: {x!r} is not allowed: every number must be finite")
    return v


def positive(x: Any, field: str, unit: str = "") -> float:
    """``x`` as a finite float > 0."""
    v = number(x, field)
    if v <= 0.0:
        u = f" {unit}" if unit else ""
        raise InputError(f"{field}: must be > 0{u}, got {x!r}")
    return v


def in_range(x: Any, field: str, lo: float, hi: float, lo_closed: bool = True, hi_closed: bool = False) -> float:
    """``x`` as a finite float in the interval [lo, hi) (closedness per the flags)."""
    v = number(x, field)
    ok = (v >= lo if lo_closed else v > lo) and (v <= hi if hi_closed else v < hi)
    if not ok:
        interval = f"{'[' if lo_closed else '('}{lo:g}, {hi:g}{']' if hi_closed else ')'}"
        raise InputError(f"{field}: must be in {interval}, got {x!r}")
    return v


def integer(x: Any, field: str, lo: int, hi: int | None = None) -> int:
    """``x`` as an int in [lo, hi]."""
    if isinstance(x, bool) or not isinstance(x, int):
        raise InputError(f"{field}: expected an integer, got {x!r}")
    if x < lo or (hi is not None and x > hi):
        rng = f"{lo}..{hi}" if hi is not None else f">= {lo}"
        raise InputError(f"{field}: must be an integer {rng}, got {x!r}")
    return int(x)


def boolean(x: Any, field: str) -> bool:
    """``x`` as a bool (TOML true/false only)."""
    if not isinstance(x, bool):
        raise InputError(f"{field}: expected true or false, got {x!r}")
    return x


def string(x: Any, field: str, choices: Iterable[str] | None = None) -> str:
    """``x`` as a str, optionally one of ``choices`` (with a "did you mean")."""
    if not isinstance(x, str):
        raise InputError(f"{field}: expected a string, got {x!r}")
    if choices is not None:
        choices = list(choices)
        if x not in choices:
            close = difflib.get_close_matches(x, choices, n=1, cutoff=0.5)
            hint = f"did you mean {close[0]!r}? " if close else ""
            raise InputError(f"{field}: {x!r} is not allowed; {hint}choose one of {', '.join(map(repr, choices))}")
    return x


def vec(x: Any, n: int, field: str, broadcast: bool = False) -> tuple[float, ...]:
    """``x`` as a tuple of ``n`` finite floats (a single number is repeated if ``broadcast``)."""
    if broadcast and isinstance(x, (int, float)) and not isinstance(x, bool):
        return (number(x, field),) * n
    if not isinstance(x, (list, tuple)):
        raise InputError(f"{field}: expected a list of {n} numbers, got {x!r}")
    if len(x) != n:
        raise InputError(f"{field}: expected {n} numbers, got {len(x)}")
    return tuple(number(v, f"{field}[{i}]") for i, v in enumerate(x))


def mat(x: Any, n: int, field: str, allow_diagonal: bool = True) -> tuple[tuple[float, ...], ...]:
    """``x`` as an n×n tuple-of-tuples; a list of n numbers is its diagonal if ``allow_diagonal``."""
    if (
        isinstance(x, (list, tuple))
        and len(x) == n
        and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in x)
    ):
        if not allow_diagonal:
            raise InputError(f"{field}: expected a {n}x{n} matrix (list of {n} rows)")
        d = vec(x, n, field)
        return tuple(tuple(d[i] if i == j else 0.0 for j in range(n)) for i in range(n))
    if not isinstance(x, (list, tuple)) or len(x) != n:
        what = f"a {n}x{n} matrix (list of {n} rows)" + (f" or its diagonal ({n} numbers)" if allow_diagonal else "")
        raise InputError(f"{field}: expected {what}, got {x!r}")
    return tuple(vec(row, n, f"{field}[{i}]") for i, row in enumerate(x))


# ============================================================================ the prescribed path
def _golden_min(f, a: float, b: float, xatol: float) -> tuple[float, float]:
    """(x*, f(x*)): golden-section search for the minimum of a unimodal f on [a, b] to ``xatol``
    (written out: importing scipy.optimize for it costs 0.7 s at every ``flexpin run``)."""
    g = (np.sqrt(5.0) - 1.0) / 2.0
    c, d = b - g * (b - a), a + g * (b - a)
    fc, fd = f(c), f(d)
    while b - a > xatol:
        if fc <= fd:
            b, d, fd = d, c, fc
            c = b - g * (b - a)
            fc = f(c)
        else:
            a, c, fc = c, d, fd
            d = a + g * (b - a)
            fd = f(d)
    return (float(c), float(fc)) if fc <= fd else (float(d), float(fd))


def _local_minima(f, t: np.ndarray, values: np.ndarray) -> list[tuple[float, float]]:
    """Refined local minima (t*, f(t*)) of a sampled scalar function, endpoints included."""
    out = []
    n = len(t)
    for k in range(n):
        left = values[k - 1] if k > 0 else np.inf
        right = values[k + 1] if k < n - 1 else np.inf
        if not (values[k] <= left and values[k] <= right):
            continue
        a, b = t[max(k - 1, 0)], t[min(k + 1, n - 1)]
        best = (float(t[k]), float(values[k]))
        if b > a:
            x, fx = _golden_min(f, float(a), float(b), 1e-9 * max(1.0, b))
            if fx < best[1]:
                best = (x, fx)
        out.append(best)
    return out


def check_path(kinematics, joint_path, duration: float, where: str = "trajectory", kinematic: bool = True) -> None:
    """Refuse a prescribed joint path that meets a kinematic or an Euler-angle singularity.

    The path is sampled (at least :data:`PATH_SAMPLES_MIN` points, :data:`PATH_SAMPLES_PER_S`
    per second) and every local minimum of the two indicators below is refined by a bounded
    scalar minimisation (golden section), so a crossing between samples is found too.

    * Euler singularity: cos ψ2 of the tip orientation below :data:`EULER_COS_MIN`
      (|ψ2| within 0.06° of π/2), where ψ1, ψ3 and P_t⁻¹ are undefined — refused anywhere.
    * Kinematic singularity: σ_min/σ_max of the body Jacobian P_t J_θ (its translational rows
      divided by the arm's reach, so both halves are per radian) below :data:`SINGULAR_RATIO`
      while the path is *moving*.  A path may start, stop or pause at rest at a singular
      configuration — the paper's own manoeuvre starts from the fully stretched arm, θ = 0,
      where J_θ has rank 5 — but not pass through one.

    Parameters
    ----------
    kinematics : RigidKinematics
        The rigid model (its ``placement`` and ``body_jacobian``).
    joint_path : callable
        ``joint_path(t) -> (θ, θ̇, θ̈)``.
    duration : float
        Length of the motion (s); the path is at rest afterwards.
    where : str
        Field name used in the message.
    kinematic : bool
        False skips the kinematic-singularity test (a prescribed joint motion inverts no J_θ).

    Raises
    ------
    SingularityError
    """
    n_s = max(PATH_SAMPLES_MIN, int(PATH_SAMPLES_PER_S * duration) + 1)
    ts = np.linspace(0.0, duration, n_s)
    reach = _reach(kinematics)

    def cos_psi2(t):
        R = kinematics.placement(joint_path(float(t))[0]).rotation
        return float(np.hypot(R[0, 0], R[1, 0]))

    def ratio(t):
        J = kinematics.body_jacobian(joint_path(float(t))[0]).copy()
        J[:3] /= reach
        s = np.linalg.svd(J, compute_uv=False)
        return float(s[-1] / s[0]) if s[0] > 0 else 0.0

    c = np.array([cos_psi2(t) for t in ts])
    for t_star, v in _local_minima(cos_psi2, ts, c):
        if v < EULER_COS_MIN:
            th = joint_path(t_star)[0]
            raise SingularityError(
                f"{where}: the tip reaches the 3-2-1 Euler singularity |psi2| = pi/2 at t = {t_star:.4g} s "
                f"(theta = {_fmt(th)} rad), where psi1, psi3 "
                f"and P_t^-1 are undefined: choose a path that keeps |psi2| < pi/2"
            )
    if not kinematic:
        return
    speeds = np.array([np.linalg.norm(joint_path(float(t))[1]) for t in ts])
    moving = 1e-3 * max(float(speeds.max()), 1e-12)
    r = np.array([ratio(t) for t in ts])
    for t_star, v in _local_minima(ratio, ts, r):
        if v < SINGULAR_RATIO and np.linalg.norm(joint_path(t_star)[1]) > moving:
            th = joint_path(t_star)[0]
            raise SingularityError(
                f"{where}: the path passes through a kinematic singularity at t = {t_star:.4g} s "
                f"(theta = {_fmt(th)} rad, "
                f"sigma_min/sigma_max of J_theta = {v:.2g} < {SINGULAR_RATIO:g}), where J_theta is rank-deficient: "
                f"choose waypoints that avoid it (a path may only start or stop at rest at a singular pose)"
            )


def _fmt(x) -> str:
    return "[" + ", ".join(f"{v:.3g}" for v in np.round(np.asarray(x, dtype=float), 6) + 0.0) + "]"


def _reach(kinematics) -> float:
    """Sum of the joint offsets and the end-effector offset: a length scale of the arm (m)."""
    m = kinematics.model
    total = sum(float(np.linalg.norm(m.jointPlacements[j].translation)) for j in range(1, m.njoints))
    total += float(np.linalg.norm(m.frames[kinematics.ee_id].placement.translation))
    return max(total, 1e-9)


# ============================================================================ environment
def check_writable_dir(path, field: str = "output.dir") -> Path:
    """Check that ``path`` is (or can be created as) a folder we can write into; create nothing.

    The nearest existing ancestor must be a folder; a temporary file is created and removed in
    it to prove it is writable (``os.access`` alone is wrong for root and for read-only mounts).

    Returns
    -------
    Path
        ``path`` as an absolute path.
    """
    p = Path(path).expanduser()
    try:
        p = p.resolve()
    except (OSError, RuntimeError) as exc:
        raise InputError(f"{field}: cannot use {path}: {exc}") from exc
    probe = p
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if not probe.is_dir():
        raise InputError(f"{field}: cannot write to {p}: {probe} exists and is not a folder")
    try:
        fd, tmp = tempfile.mkstemp(prefix=".flexpin-probe.", dir=probe)
        os.close(fd)
        os.unlink(tmp)
    except OSError as exc:
        raise InputError(f"{field}: cannot write to {p}: {exc.strerror or exc} ({probe})") from exc
    return p


def check_port_free(port: Any, field: str = "--port", host: str = "127.0.0.1", tries: int = 1) -> int:
    """Check that one of the TCP ports ``port … port + tries − 1`` on loopback is free for the
    viewer's server (the viewer takes the first free one); binds and releases each probe.

    Returns
    -------
    int
        The first free port.
    """
    if isinstance(port, bool) or not isinstance(port, int) or not 1024 <= port <= 65535:
        raise InputError(f"{field}: must be a TCP port number 1024..65535, got {port!r}")
    last = min(65535, port + max(1, int(tries)) - 1)
    for p in range(port, last + 1):
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as servers do: only a listener conflicts
        try:
            s.bind((host, p))
            return p
        except OSError as exc:
            if exc.errno not in (errno.EADDRINUSE, errno.EACCES):
                raise InputError(f"{field}: cannot use port {p} on {host}: {exc.strerror or exc}") from exc
        finally:
            s.close()
    span = f"port {port} is" if last == port else f"ports {port}..{last} are all"
    raise InputError(
        f"{field}: {span} in use on {host} (other meshcat servers?): stop them or give --port with a free port"
    )
