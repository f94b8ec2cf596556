"""Small input validators shared by the modules (clear errors instead of numpy tracebacks)."""

from __future__ import annotations

import numpy as np

from .errors import InputError


def vector(x, n: int, name: str) -> np.ndarray:
    """Return ``x`` as a finite float vector of length ``n`` or raise :class:`InputError`."""
    try:
        a = np.asarray(x, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name}: expected {n} numbers, got {x!r}") from exc
    if a.shape != (n,):
        raise InputError(f"{name}: expected shape ({n},), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InputError(f"{name}: contains NaN or inf: {a}")
    return a


def matrix(x, shape: tuple[int, int], name: str) -> np.ndarray:
    """Return ``x`` as a finite float matrix of ``shape`` or raise :class:`InputError`."""
    try:
        a = np.asarray(x, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name}: expected a {shape[0]}x{shape[1]} matrix, got {x!r}") from exc
    if a.shape != shape:
        raise InputError(f"{name}: expected shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InputError(f"{name}: contains NaN or inf")
    return a


def positive(x, name: str) -> float:
    """Return ``x`` as a finite float > 0 or raise :class:`InputError`."""
    try:
        v = float(x)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name}: expected a positive number, got {x!r}") from exc
    if not np.isfinite(v) or v <= 0.0:
        raise InputError(f"{name}: must be a finite number > 0, got {x!r}")
    return v
