"""Signal handling that makes an interrupted run leave complete files or none."""

from __future__ import annotations

import contextlib
import signal
import threading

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
