"""numba's ``njit`` and ``intrinsic``, deferred until a kernel is first compiled or called.

A kernel module decorated with these imports without numba (0.2 s): a process that runs the
ahead-of-time kernels (:mod:`flexpin._aot`) needs the modules' Python parts — the chain
description, the packed laws, the status codes — but not numba.  The first call of any deferred
function (or a look at a dispatcher attribute such as ``signatures``) imports numba, creates
every pending dispatcher and puts each in place of its stand-in in the kernel modules, so that
numba resolves the kernels' calls of one another to real dispatchers.  Functions decorated
after that are numba's own at once.
"""
from __future__ import annotations

import sys
from typing import Any, Callable

#: the modules whose globals hold kernels (see flexpin._jit_cache.KERNEL_MODULES)
from ._jit_cache import KERNEL_MODULES

_PENDING: list = []
_REAL = [False]


class Deferred:
    """Stands for a numba dispatcher (or intrinsic) until numba is needed."""

    def __init__(self, fn: Callable, kind: str, options: dict):
        self.py_func, self._kind, self._options, self._real = fn, kind, options, None
        self.__name__, self.__qualname__ = fn.__name__, fn.__qualname__
        self.__module__, self.__doc__, self.__wrapped__ = fn.__module__, fn.__doc__, fn

    def _make(self):
        if self._kind == "intrinsic":
            from numba.core.extending import intrinsic as nb_intrinsic

            return nb_intrinsic(self.py_func)
        from numba import njit as nb_njit

        return nb_njit(**self._options)(self.py_func)

    def real(self):
        """The numba object (creating every pending one first)."""
        if self._real is None:
            realize_all()
        return self._real

    def __call__(self, *args, **kwargs):
        return self.real()(*args, **kwargs)

    def __getattr__(self, name: str) -> Any:
        if name.startswith("__") or name in ("py_func", "_kind", "_options", "_real"):
            raise AttributeError(name)   # (copy, pickle, inspect: not a reason to import numba)
        return getattr(self.real(), name)

    def __repr__(self) -> str:
        return f"<deferred numba function {self.__module__}.{self.__qualname__}>"


def realize_all() -> None:
    """Import numba, create every pending dispatcher and replace the stand-ins in the kernel
    modules' globals (intrinsics first: the dispatchers' code refers to them)."""
    _REAL[0] = True
    for d in sorted(_PENDING, key=lambda d: d._kind != "intrinsic"):
        if d._real is None:
            d._real = d._make()
    _PENDING.clear()
    for m in KERNEL_MODULES:
        mod = sys.modules.get(f"flexpin.{m}")
        if mod is None:
            continue
        for k, v in list(vars(mod).items()):
            if isinstance(v, Deferred):
                setattr(mod, k, v._real if v._real is not None else v.real())


def _defer(fn: Callable, kind: str, options: dict):
    d = Deferred(fn, kind, options)
    if _REAL[0]:   # numba is in use already: the real thing at once
        d._real = d._make()
        return d._real
    _PENDING.append(d)
    return d


def njit(*args, **options):
    """``numba.njit``, deferred (same options)."""
    if args and callable(args[0]) and not options:
        return _defer(args[0], "njit", {})
    return lambda fn: _defer(fn, "njit", options)


def intrinsic(fn: Callable):
    """``numba.core.extending.intrinsic``, deferred."""
    return _defer(fn, "intrinsic", {})
