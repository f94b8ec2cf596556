"""A run sampled for drawing: the result read and checked, keyframes at a fixed rate, the
magnified configurations and the scene poses of every keyframe (:func:`prepare`, :class:`Frames`).

What :mod:`flexpin.viz.viewer` draws, exports and plays; no meshcat here.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..model.arm import FlexibleArm
from ..model.presets import arm_from_description
from ..sim.result import Result, load_result
from .scene import ArmDrawing, arm_drawing, default_magnification, frame_times, interpolate_rows, magnified

#: Keyframes per second of simulated time.
DEFAULT_FPS = 30.0
#: Cylinder segments per flexible link.
DEFAULT_SEGMENTS = 10


# ====================================================================== inputs
def _result(result) -> tuple[Result, str]:
    if isinstance(result, Result):
        return result, "run"
    if isinstance(result, (str, Path)):
        return load_result(result), Path(result).stem
    raise InputError(f"result: expected a flexpin Result or a result file path, got {type(result).__name__}")


def _arm_for(result: Result, arm: FlexibleArm | None) -> FlexibleArm:
    if arm is None:
        d = (result.meta or {}).get("arm")
        if not isinstance(d, dict):
            raise InputError(
                "result.meta['arm']: missing, so the file does not say which arm made it; "
                "pass arm=... (or write runs with meta={'arm': arm.describe()})"
            )
        arm = arm_from_description(d)
    q = np.asarray(result.q)
    if q.ndim != 2 or q.shape[1] != arm.nq:
        raise InputError(f"result.q: expected shape (N, {arm.nq}) for this arm, got {q.shape}")
    return arm


def _positive(x, name: str, upper: float = np.inf) -> float:
    try:
        v = float(x)
    except (TypeError, ValueError):
        raise InputError(f"{name}: must be a number, got {x!r}") from None
    if not (np.isfinite(v) and 0 < v <= upper):
        raise InputError(f"{name}: must be > 0 and <= {upper:g}, got {x!r}")
    return v


# ====================================================================== sampled run
@dataclass
class Frames:
    """A run sampled for drawing.

    Attributes
    ----------
    times : ndarray (F,)
        Simulated times of the keyframes (s).
    q_draw : ndarray (F, nq)
        Drawn (magnified) configurations.
    poses : list[dict]
        Per keyframe: scene path → 4×4 pose in the arm base frame.
    tip : ndarray (F, 3)
        Drawn end-effector positions.
    desired : ndarray (K, 3) or None
        Desired tip positions ρ_d at the result's own samples, when the result has them.
    magnification, fps : float
    """

    times: np.ndarray
    q_draw: np.ndarray
    poses: list
    tip: np.ndarray
    desired: np.ndarray | None
    magnification: float
    fps: float

    @property
    def duration(self) -> float:
        """Simulated time spanned (s)."""
        return float(self.times[-1] - self.times[0])


def prepare(
    result,
    arm: FlexibleArm | None = None,
    fps: float = DEFAULT_FPS,
    magnification: float | None = None,
    n_segments: int = DEFAULT_SEGMENTS,
) -> tuple[ArmDrawing, Frames]:
    """Sample a run for drawing.

    Parameters
    ----------
    result : Result or path
        A run (``flexpin.simulate``) or its ``.npz`` file.
    arm : FlexibleArm, optional
        The arm that made it; default: rebuilt from ``result.meta["arm"]``.
    fps : float
        Keyframes per second of simulated time (0 < fps <= 240); q is interpolated linearly.
    magnification : float, optional
        Deflection magnification M >= 0 (q_e drawn as M q_e); default
        :func:`~flexpin.viz.scene.default_magnification`.
    n_segments : int
        Segments per flexible link.

    Raises
    ------
    InputError
        Missing/corrupt file, a result that does not fit the arm, non-finite data, bad options.
    """
    result, _ = _result(result)
    arm = _arm_for(result, arm)
    fps = _positive(fps, "fps", 240.0)
    t = np.asarray(result.t, dtype=float)
    q = np.asarray(result.q, dtype=float)
    if t.ndim != 1 or len(t) == 0 or len(t) != len(q):
        raise InputError(f"result.t: expected one time per row of result.q ({len(q)}), got shape {t.shape}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(q))):
        raise InputError("result.q: contains non-finite values; nothing sensible to draw")
    if len(t) > 1 and np.any(np.diff(t) <= 0):
        raise InputError("result.t: times must increase strictly")
    if magnification is None:
        magnification = default_magnification(arm, q)
    else:
        try:
            magnification = float(magnification)
        except (TypeError, ValueError):
            raise InputError(f"magnification: must be a number >= 0, got {magnification!r}") from None
        if not (np.isfinite(magnification) and 0 <= magnification <= 1e6):
            raise InputError(f"magnification: must be a number in 0 … 1e6, got {magnification!r}")
    drawing = arm_drawing(arm, n_segments)
    times = frame_times(t[0], t[-1], fps) if len(t) > 1 else t.copy()
    qf = interpolate_rows(t, q, times) if len(t) > 1 else q.copy()
    q_draw = magnified(arm, qf, magnification)
    poses, tips = drawing.poses_many(q_draw)
    desired = None
    rho_d = (result.extra or {}).get("rho_d")
    if rho_d is not None:
        rho_d = np.asarray(rho_d, dtype=float)
        if rho_d.ndim == 2 and rho_d.shape[1] >= 3 and len(rho_d) == len(t) and np.all(np.isfinite(rho_d[:, :3])):
            desired = rho_d[:, :3].copy()
        else:
            raise InputError(f"result.extra['rho_d']: expected shape ({len(t)}, 6) of finite values, got {rho_d.shape}")
    return drawing, Frames(times, q_draw, poses, np.array(tips), desired, magnification, fps)
