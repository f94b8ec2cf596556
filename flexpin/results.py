"""Result files: one ``.npz`` per run (all time histories + JSON metadata), written atomically."""
from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import numpy as np

from .errors import InputError
from .simulate import Result

_ARRAYS = ("t", "q", "v", "z", "tau", "tip_pose", "tip_velocity")


def atomic_write_bytes(path, data: bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file in the same folder and a rename,
    so that a reader (or an interrupted run) sees either the whole file or none."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    return path


def atomic_write_text(path, text: str) -> Path:
    """Text version of :func:`atomic_write_bytes` (UTF-8)."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def save_result(result: Result, path) -> Path:
    """Write ``result`` to ``path`` (.npz): arrays, extra arrays and a JSON header."""
    import io

    header = dict(status=result.status, message=result.message, t_end=result.t_end,
                  stats=result.stats, meta=result.meta)
    arrays = {k: np.asarray(getattr(result, k)) for k in _ARRAYS}
    arrays.update({f"extra_{k}": np.asarray(v) for k, v in result.extra.items()})
    arrays["header_json"] = np.array(json.dumps(header, default=_jsonable))
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return atomic_write_bytes(path, buf.getvalue())


def load_result(path) -> Result:
    """Read a result file written by :func:`save_result`.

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
            extra = {k[6:]: f[k] for k in f.files if k.startswith("extra_")}
            header = json.loads(str(f["header_json"]))
    except InputError:
        raise
    except Exception as exc:  # zipfile.BadZipFile, ValueError, OSError, json errors
        raise InputError(f"result: cannot read {path}: {exc}") from exc
    return Result(**data, status=header["status"], message=header["message"], t_end=header["t_end"],
                  stats=header["stats"], meta=header["meta"], extra=extra)


def _jsonable(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    return str(o)
