"""Result files: one ``.npz`` per run (all time histories + JSON metadata), written atomically,
and the signal handling that makes an interrupted run leave complete files or none.
"""
from __future__ import annotations

import contextlib
import json
import os
import signal
import tempfile
import threading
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
        os.fchmod(fd, 0o666 & ~_umask())  # mkstemp makes 0600; a result file is an ordinary file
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


def _umask() -> int:
    um = os.umask(0o022)
    os.umask(um)
    return um


def atomic_write_text(path, text: str) -> Path:
    """Text version of :func:`atomic_write_bytes` (UTF-8)."""
    return atomic_write_bytes(path, text.encode("utf-8"))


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

    header = dict(status=result.status, message=result.message, t_end=result.t_end,
                  stats=result.stats, meta=result.meta)
    arrays = {k: np.asarray(getattr(result, k)) for k in _ARRAYS}
    arrays.update({f"extra_{k}": np.asarray(v) for k, v in result.extra.items()})
    arrays["header_json"] = np.array(json.dumps(header, default=_jsonable))
    buf = io.BytesIO()
    # uncompressed: the samples are float64 noise to zlib (measured, a 30 s paper run: 2.8 MB
    # against 2.5 MB compressed, written in 3.5 ms against 99 ms)
    np.savez(buf, **arrays)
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


# ============================================================================ interrupted runs
#: Exit status of a process stopped by each signal (128 + number), as shells report it.
SIGNAL_EXIT = {signal.SIGINT: 130, signal.SIGTERM: 143}


class Interrupted(KeyboardInterrupt):
    """A run stopped by Ctrl-C or SIGTERM; ``signum`` says which (SIGINT when unknown)."""

    def __init__(self, signum: int = signal.SIGINT):
        super().__init__(signal.Signals(signum).name)
        self.signum = int(signum)


def _in_main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


@contextlib.contextmanager
def interrupt_on_signals():
    """Inside the block, SIGTERM (like Ctrl-C) raises :class:`Interrupted` in the main thread.

    Outside the main thread (where Python cannot install handlers) this does nothing.
    The previous handlers are restored on exit.
    """
    if not _in_main_thread():
        yield
        return

    def handler(signum, frame):
        raise Interrupted(signum)

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


@contextlib.contextmanager
def deferred_interrupts():
    """Hold SIGINT/SIGTERM while the block runs (e.g. writing a set of result files), then
    raise :class:`Interrupted` if one arrived, so the set is written completely or not started."""
    if not _in_main_thread():
        yield
        return
    got: list[int] = []

    def handler(signum, frame):
        got.append(signum)

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    if got:
        raise Interrupted(got[0])
