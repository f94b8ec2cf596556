"""Where the runs of a sweep execute: this process, a local process pool, or a Dask cluster.

Each backend submits :func:`~flexpin.study.execute.execute_run` calls and hands back finished
ones as they complete; a run that is lost (a killed pool process, a Dask worker gone for good)
comes back as :class:`RunLost`, not as a result.
"""

from __future__ import annotations

import concurrent.futures as cf
import os
import signal
import time

from ..errors import InputError
from .execute import execute_run

__all__ = ["RunLost", "make_backend", "default_workers"]


class RunLost(Exception):
    """A run that did not finish because its worker was lost (not a verdict on the run)."""


def default_workers() -> int:
    """The cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


def _ignore_sigint() -> None:
    # Ctrl-C goes to the whole process group: the sweep's own process handles it (it keeps the
    # finished runs and lets the running ones end); the pool's processes ignore it
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _started() -> int:
    # busy long enough that each of the first submissions finds no idle worker and forks one
    time.sleep(0.1)
    return os.getpid()


class _Inline:
    """Runs in this process, one at a time (``workers=1``)."""

    name = "1 process"

    def __init__(self):
        self._queue = []

    def submit(self, plan):
        self._queue.append(plan)
        return plan

    def wait(self, pending, timeout):
        plan = self._queue.pop(0)
        return [(plan, execute_run(plan))]

    def cancel(self):
        self._queue.clear()

    def drain(self):
        return []

    def close(self):
        pass


class _Pool:
    """A local process pool (fork on Linux: the workers inherit the imported modules)."""

    def __init__(self, workers: int):
        import multiprocessing as mp

        method = "fork" if "fork" in mp.get_all_start_methods() else "spawn"
        self.ex = cf.ProcessPoolExecutor(
            max_workers=workers, mp_context=mp.get_context(method), initializer=_ignore_sigint
        )
        self.name = f"{workers} local processes"
        self.futs = {}
        # fork every worker now, before the progress bar's thread exists (a fork copies only the
        # forking thread, and a lock another thread held would stay held in the child)
        for f in [self.ex.submit(_started) for _ in range(workers)]:
            f.result()

    def submit(self, plan):
        f = self.ex.submit(execute_run, plan)
        self.futs[f] = plan
        return f

    def wait(self, pending, timeout):
        done, _ = cf.wait(pending, timeout=timeout, return_when=cf.FIRST_COMPLETED)
        out = []
        for f in done:
            plan = self.futs.pop(f)
            try:
                out.append((f, f.result()))
            except cf.process.BrokenProcessPool as exc:
                out.append((f, RunLost(f"{plan.run_id}: a pool process died ({exc})")))
            except cf.CancelledError:
                out.append((f, RunLost(f"{plan.run_id}: cancelled")))
        return out

    def cancel(self):
        for f in list(self.futs):
            f.cancel()

    def drain(self):
        """(plan, row) of the runs already running when the sweep was stopped, once they end
        (the others are cancelled)."""
        self.cancel()
        out = []
        for f, plan in list(self.futs.items()):
            if f.cancelled():
                continue
            try:
                out.append((plan, f.result()))
            except Exception:  # a process that died with the interrupt: the run is missing
                pass
        self.futs.clear()
        return out

    def close(self):
        self.ex.shutdown(wait=True, cancel_futures=True)


class _Dask:
    """A Dask distributed client: the given one, or one connected to ``scheduler``."""

    def __init__(self, client=None, scheduler: str | None = None):
        try:
            import distributed
        except ImportError as exc:
            raise InputError(
                "--scheduler: Dask is not installed; pip install 'flexpin[dask]' (dask[distributed])"
            ) from exc
        self.distributed = distributed
        self.own = client is None
        if client is None:
            try:
                client = distributed.Client(scheduler, timeout=10)
            except (OSError, TimeoutError, ValueError) as exc:
                raise InputError(f"--scheduler: cannot reach the Dask scheduler at {scheduler}: {exc}") from exc
        self.client = client
        self.name = f"Dask scheduler {getattr(client.scheduler, 'address', '?')}"
        self.futs = {}

    def submit(self, plan):
        f = self.client.submit(execute_run, plan, pure=False, key=f"flexpin-{plan.run_id}-{os.getpid()}-{id(plan)}")
        self.futs[f] = plan
        return f

    def wait(self, pending, timeout):
        d = self.distributed
        try:
            done, _ = d.wait(list(pending), timeout=timeout, return_when="FIRST_COMPLETED")
        except (TimeoutError, getattr(d, "TimeoutError", TimeoutError)):
            return []
        out = []
        for f in done:
            plan = self.futs.pop(f)
            if f.status == "finished":
                out.append((f, f.result()))
            elif f.status == "cancelled":
                out.append((f, RunLost(f"{plan.run_id}: cancelled")))
            else:
                exc = f.exception()
                if "KilledWorker" in type(exc).__name__:
                    out.append((f, RunLost(f"{plan.run_id}: its Dask workers were lost ({exc})")))
                else:
                    raise exc
        return out

    def cancel(self):
        if self.futs:
            self.client.cancel(list(self.futs))

    def drain(self):
        """(plan, row) of the runs that finished on the cluster by now; the others are cancelled."""
        out = [(plan, f.result()) for f, plan in self.futs.items() if f.status == "finished"]
        self.cancel()
        self.futs.clear()
        return out

    def close(self):
        if self.own:
            self.client.close()


def make_backend(workers: int | None = None, client=None, scheduler: str | None = None):
    """The backend of :func:`flexpin.study.sweep`: Dask if ``client`` or ``scheduler`` is
    given, else ``workers`` local processes (all cores by default; 1 runs in this process)."""
    if client is not None or scheduler is not None:
        if workers is not None:
            raise InputError("--workers: not used with a Dask scheduler (the cluster has its workers)")
        return _Dask(client, scheduler)
    if workers is None:
        workers = default_workers()
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise InputError(f"--workers: must be a whole number >= 1, got {workers!r}")
    return _Inline() if workers == 1 else _Pool(workers)
