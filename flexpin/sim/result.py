"""The :class:`Result` of a simulation and its ``.npz`` file (all time histories + JSON metadata)."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from .files import _jsonable, atomic_write_bytes

_ARRAYS = ("t", "q", "v", "z", "tau", "tip_pose", "tip_velocity")


@dataclass
class Result:
    """Time histories of one simulation (one row per output time).

    Attributes
    ----------
    t : (N,) ; q, v : (N, nq) ; z : (N, n_states) ; tau : (N, n_joints)
    tip_pose, tip_velocity : (N, 6)   ρ and ρ̇ of the flexible tip.  The 3-2-1 angles are an
        output convention: where the tip is at their singularity (|ψ2| = π/2) the angle entries
        of both are NaN, and ``tip_quaternion`` still gives the orientation.
    tip_quaternion : (N, 4) or None   the tip orientation as a unit quaternion [x, y, z, w]
        (Pinocchio's and scipy's order), defined everywhere; None for files written before it.
    status : "ok", "diverged" or "failed"; ``message`` says why, ``t_end`` where it stopped.
    stats : integrator statistics (steps, function/Jacobian evaluations, LU decompositions,
        wall time).
    meta : free-form description (model, controller, scenario) written with the file.
    """

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    z: np.ndarray
    tau: np.ndarray
    tip_pose: np.ndarray
    tip_velocity: np.ndarray
    status: str = "ok"
    message: str = ""
    t_end: float = 0.0
    stats: dict = field(default_factory=dict)
    meta: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)
    tip_quaternion: np.ndarray | None = None

    @property
    def ok(self) -> bool:
        """True when the run reached t_final without divergence or failure."""
        return self.status == "ok"

    def save(self, path) -> Path:
        """Write this result to an ``.npz`` file atomically (see :func:`save_result`).

        Parameters
        ----------
        path : str or Path
            A file ending in ``.npz``, or a folder.

        Returns
        -------
        Path
            The file written.
        """
        return save_result(self, path)


def result_path(result: Result, path) -> Path:
    """Where :func:`save_result` writes: ``path`` itself if it names an ``.npz`` file, else the
    folder ``path`` and the file ``<result.meta["name"] or "result">.npz`` in it."""
    path = Path(path)
    if path.suffix == ".npz" and not path.is_dir():
        return path
    name = str((result.meta or {}).get("name") or "result")
    return path / f"{name}.npz"


def save_result(result: Result, path) -> Path:
    """Write ``result`` atomically (.npz): arrays, extra arrays and a JSON header.

    Parameters
    ----------
    result : Result
    path : str or Path
        A file ending in ``.npz``, or a folder (created if needed) that receives
        ``<result.meta["name"]>.npz`` (``result.npz`` when the result has no name).

    Returns
    -------
    Path
        The file written.
    """
    import io

    path = result_path(result, path)

    header = dict(
        status=result.status, message=result.message, t_end=result.t_end, stats=result.stats, meta=result.meta
    )
    arrays = {k: np.asarray(getattr(result, k)) for k in _ARRAYS}
    if result.tip_quaternion is not None:
        arrays["tip_quaternion"] = np.asarray(result.tip_quaternion)
    arrays.update({f"extra_{k}": np.asarray(v) for k, v in result.extra.items()})
    arrays["header_json"] = np.array(json.dumps(header, default=_jsonable))
    buf = io.BytesIO()
    # uncompressed: the samples are float64 noise to zlib (measured, a 30 s paper run: 2.8 MB
    # against 2.5 MB compressed, written in 3.5 ms against 99 ms)
    np.savez(buf, **arrays)
    return atomic_write_bytes(path, buf.getvalue())


def load_result(path) -> Result:
    """Read a result file written by :func:`save_result`.

    Parameters
    ----------
    path : str or Path
        An ``.npz`` file (any version of flexpin's result files).

    Returns
    -------
    Result

    Raises
    ------
    InputError
        If the file is missing, not an npz, or lacks the expected arrays.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"result: file not found: {path}")
    try:
        with np.load(path, allow_pickle=False) as f:
            missing = [k for k in _ARRAYS + ("header_json",) if k not in f.files]
            if missing:
                raise InputError(f"result: {path} is not a flexpin result file (missing {missing})")
            data = {k: f[k] for k in _ARRAYS}
            quat = f["tip_quaternion"] if "tip_quaternion" in f.files else None  # (absent in older files)
            extra = {k[6:]: f[k] for k in f.files if k.startswith("extra_")}
            header = json.loads(str(f["header_json"]))
    except InputError:
        raise
    except Exception as exc:  # zipfile.BadZipFile, ValueError, OSError, json errors
        raise InputError(f"result: cannot read {path}: {exc}") from exc
    return Result(
        **data,
        status=header["status"],
        message=header["message"],
        t_end=header["t_end"],
        stats=header["stats"],
        meta=header["meta"],
        extra=extra,
        tip_quaternion=quat,
    )
