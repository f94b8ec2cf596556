"""Kernel calls through the callee's address (flexpin._kernels.calls): the same values and errors as
a direct call, no callee code in the caller, and a cached caller that works in a new process."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from numba import njit
from numpy.testing import assert_allclose, assert_array_equal

from numba import types

from flexpin._kernels.calls import call_kernel, call_kernel_returning, unowned


@njit
def _callee(a, b, s):
    if s < 0.0:
        raise ValueError("s must be non-negative")
    out = np.empty(a.size)
    for i in range(a.size):
        out[i] = a[i] * s + b[i, 0]
    return out, a.sum()


@njit
def _through_address(a, b, s):
    acc = np.zeros(a.size)
    total = 0.0
    for k in range(3):
        out, tot = call_kernel(_callee, a, b, s + k)
        acc += out
        total += tot
    return acc, total


@njit
def _int_argument(a, b, k):
    return call_kernel(_callee, a, b, k)  # an int64 where the callee was typed with a float64


def test_a_call_through_the_address_returns_what_a_direct_call_returns():
    rng = np.random.default_rng(0)
    a, b = rng.standard_normal(7), rng.standard_normal((7, 2))
    acc, total = _through_address(a, b, 0.5)
    expected = sum(_callee(a, b, 0.5 + k)[0] for k in range(3))
    assert_array_equal(acc, expected)
    assert total == pytest.approx(3 * a.sum(), rel=1e-15)


def test_the_callee_is_not_compiled_into_the_caller():
    a, b = np.ones(3), np.ones((3, 2))
    _through_address(a, b, 1.0)
    ir = _through_address.inspect_llvm(_through_address.signatures[0])
    defined = [line for line in ir.splitlines() if line.startswith("define")]
    assert defined, "no function defined in the caller's module"
    assert not any("_callee" in line for line in defined), defined


def test_an_exception_of_the_callee_reaches_the_caller_unchanged():
    with pytest.raises(ValueError, match="s must be non-negative"):
        _through_address(np.ones(3), np.ones((3, 2)), -5.0)


def test_arguments_are_cast_to_the_callee_signature():
    a, b = np.arange(4.0), np.ones((4, 1))
    out, total = _int_argument(a, b, 2)
    assert_allclose(out, 2 * a + 1)
    assert total == a.sum()


@njit
def _scaled(a, s=3.0):
    return a * s


@njit
def _default_left_out(a):
    return call_kernel(_scaled, a), call_kernel(_scaled, a, 0.5)


def test_a_default_the_call_leaves_out_is_the_callee_default():
    a = np.arange(3.0)
    left_out, given = _default_left_out(a)
    assert_array_equal(left_out, 3.0 * a)
    assert_array_equal(given, 0.5 * a)


def test_a_kernel_defined_in_a_function_is_refused_with_the_fix():
    from numba.core.errors import TypingError

    @njit
    def local(x):
        return x

    @njit
    def caller(x):
        return call_kernel(local, x)

    with pytest.raises(TypingError, match="define the kernel at module level"):
        caller(1.0)


@njit
def _declared_callee(a, s):
    return a * s, a.size


def _declared_returns(argtypes):
    a, _ = argtypes
    return types.Tuple((a, types.int64))


_call_declared = call_kernel_returning(_declared_callee, _declared_returns)


@njit
def _declared_caller(a, s):
    out, n = _call_declared(a, s)
    return out.sum() + n


@njit
def _never_called_callee(a):
    return a + 1.0


@njit
def _declared_caller_not_run(a, run):
    if run:
        return _call_never(a)
    return a


_call_never = call_kernel_returning(_never_called_callee, lambda argtypes: argtypes[0])


def test_a_declared_call_compiles_no_callee_until_it_runs():
    a = np.arange(4.0)
    assert_array_equal(_declared_caller_not_run(a, False), a)
    assert _declared_caller_not_run.signatures  # the caller compiled,
    assert not _never_called_callee.signatures  # its callee not, since the call never ran
    assert_array_equal(_declared_caller_not_run(a, True), a + 1.0)  # the first call compiles it
    assert len(_never_called_callee.signatures) == 1


def test_a_declared_call_returns_what_a_direct_call_returns():
    a = np.arange(5.0)
    assert _declared_caller(a, 2.0) == (a * 2.0).sum() + 5


@njit
def _uncompiled_callee(a, s):
    return a * s, a.size


@njit
def _compiled_callee(a, s):
    return a * s, a.size


@njit
def _wrong_at_run_time(a, s):
    return _call_uncompiled(a, s)


@njit
def _wrong_at_typing(a, s):
    return _call_compiled(a, s)


_call_uncompiled = call_kernel_returning(_uncompiled_callee, lambda argtypes: argtypes[0])
_call_compiled = call_kernel_returning(_compiled_callee, lambda argtypes: argtypes[0])


def test_a_wrong_declaration_is_refused_naming_the_kernel():
    from numba.core.errors import TypingError

    a = np.arange(3.0)
    # the callee not yet compiled: its first call finds the real return type and refuses it
    with pytest.raises(TypeError, match="_uncompiled_callee"):
        _wrong_at_run_time(a, 1.0)
    # the callee compiled before its caller: typing the call refuses it, naming the fix
    _compiled_callee(a, 1.0)
    with pytest.raises(TypingError, match="correct the declaration"):
        _wrong_at_typing(a, 1.0)


_MODULE = """
import numpy as np
from numba import njit
from numba import types

from flexpin._kernels.calls import call_kernel, call_kernel_returning

@njit(cache=True)
def callee(x):
    return 2.0 * x + 1.0

@njit(cache=True)
def caller(x):
    return call_kernel(callee, x).sum()
"""

_RUN = """
import numpy as np, cachedmod
print(cachedmod.caller(np.arange(5.0)), sum(cachedmod.caller.stats.cache_hits.values()),
      sum(cachedmod.callee.stats.cache_hits.values()), sum(cachedmod.callee.stats.cache_misses.values()))
"""


def test_a_cached_caller_resolves_its_callee_in_a_new_process(tmp_path):
    (tmp_path / "cachedmod.py").write_text(textwrap.dedent(_MODULE))
    env = {**os.environ, "PYTHONPATH": str(tmp_path), "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    runs = [
        subprocess.run([sys.executable, "-c", _RUN], env=env, capture_output=True, text=True, check=True).stdout.split()
        for _ in range(2)
    ]
    assert runs[0] == ["25.0", "0", "0", "1"]  # both compiled, the callee once
    # the caller loaded from the cache; its callee resolved anew, loaded from the cache and not compiled again
    assert runs[1] == ["25.0", "1", "1", "0"]


def _kernel_only_names() -> set[str]:
    import importlib

    from flexpin._kernels._cache import KERNEL_MODULES

    names = set()
    for m in KERNEL_MODULES:
        for name, obj in vars(importlib.import_module(f"flexpin._kernels.{m}")).items():
            if getattr(obj, "targetoptions", {}).get("no_cpython_wrapper"):
                names.add(name)
    return names


def test_no_code_outside_the_kernels_calls_a_kernel_without_a_python_wrapper():
    """A call from Python of a kernel_only kernel would crash the interpreter: outside
    flexpin/_kernels such a kernel may only be compiled (``kernel.compile(sig)``)."""
    import re
    from pathlib import Path

    names = _kernel_only_names()
    assert {"_advance", "_jacobian", "_law_jacobian", "_law_output"} <= names
    root = Path(__file__).resolve().parents[2]
    sources = [p for d in ("flexpin", "scripts", "tests") for p in (root / d).rglob("*.py")]
    sources = [p for p in sources if "_kernels" not in p.parts]
    call = re.compile(r"(?<![\w.])(?:\w+\.)*(" + "|".join(sorted(names)) + r")\s*\(")
    offenders = [
        f"{p.relative_to(root)}:{i}: {line.strip()}"
        for p in sources
        for i, line in enumerate(p.read_text().splitlines(), 1)
        if call.search(line) and not line.lstrip().startswith(("def ", "#"))
    ]
    assert not offenders, offenders


# ---------------------------------------------------------------- borrowed arguments (unowned)
_Pack = __import__("collections").namedtuple("_Pack", ["a", "b", "inner", "n"])


@njit
def _sum_pack(p, i):
    return p.a[i % p.a.size] + p.b[0, i % p.b.shape[1]] + p.inner[0][0] + p.n


@njit
def _borrowing(p, m):
    u = unowned(p)
    total = 0.0
    for i in range(m):
        total += call_kernel(_sum_pack, u, i)
    u.a[0] += 1.0  # (the same memory as the caller's array)
    return total, u.a[1:].copy()


def test_unowned_arrays_are_the_callers_data_and_their_owners_are_untouched():
    """``unowned`` gives the same values (a NamedTuple with a nested tuple, through a call by
    address), writes reach the caller's arrays, and the arrays' reference counts are as before:
    nothing was counted on objects it no longer owns."""
    import sys

    a, b = np.arange(4.0), np.arange(6.0).reshape(2, 3)
    inner = (np.array([0.5]), np.zeros(2))
    p = _Pack(a, b, inner, 2)
    refs = [sys.getrefcount(x) for x in (a, b, inner[0])]
    total, tail = _borrowing(p, 12)
    expected = sum(np.arange(4.0)[i % 4] + b[0, i % 3] + 0.5 + 2 for i in range(12))
    assert total == expected
    assert_array_equal(tail, [1.0, 2.0, 3.0])
    assert a[0] == 1.0  # written through the borrowed view
    tail[0] = -1.0  # a copy: the caller's array is not its owner
    assert a[1] == 1.0
    assert [sys.getrefcount(x) for x in (a, b, inner[0])] == refs


@njit
def _borrow_with_a_list(a, lst, m):
    total = 0.0
    for _ in range(m):
        u, items = unowned((a, lst))
        total += u[0] + items[0]
    return total


@njit
def _returned(a):
    return unowned(a)


def test_unowned_keeps_reference_counted_leaves_and_strips_arrays():
    """A reference-counted leaf that is not an array (a typed list) keeps its owner and its count
    (numba takes the intrinsic's result as a new reference: an uncounted leaf was freed early and
    corrupted the heap); an array comes back without an owner, which is why such an array must
    never be returned to Python (``base`` None: nothing keeps its data alive)."""
    from numba.typed import List

    lst = List([1.5, 2.5])
    a = np.arange(3.0) + 1.0
    for _ in range(3):
        assert _borrow_with_a_list(a, lst, 50) == 50 * (1.0 + 1.5)
    assert list(lst) == [1.5, 2.5] and len(lst) == 2
    lst.append(3.5)  # (a freed list's storage would not take this)
    assert list(lst) == [1.5, 2.5, 3.5]
    view = _returned(a)
    assert view.base is None and np.shares_memory(view, a)
