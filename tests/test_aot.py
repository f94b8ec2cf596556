"""The ahead-of-time kernels (flexpin._aot), the deferred numba decorators (flexpin._jit) and the
derivative-pass callback of the compiled integration: same numbers as numba's just-in-time
kernels, no numba in a process that has the module, other argument types still served."""
from __future__ import annotations

import gc
import importlib
import json
import os
import subprocess
import sys
from collections import namedtuple
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

import flexpin
from flexpin import _aot

from conftest import random_state

numba = pytest.importorskip("numba")


# ---------------------------------------------------------------------------- type keys
_P = namedtuple("_P", "a b")
_Q = namedtuple("_Q", "a b")
_P2 = namedtuple("_P", "a b")   # another class of the same name


def _values():
    a = np.arange(12.0).reshape(3, 4)
    ro = np.ones(3)
    ro.flags.writeable = False
    return [1.0, 2.5, 3, -7, True, False, np.float64(1.0), np.int64(2), np.float32(1.0), np.bool_(True),
            np.ones(3), np.ones(3, dtype=np.int64), np.ones(3, dtype=np.float32), np.ones(3, dtype=np.bool_),
            a, a.T, a[:, ::2], a[0], a[:, 0], ro, np.ones((1, 3)), np.ones((3, 1)), np.zeros(0),
            np.ones((2, 2, 2)), (1.0, 2.0), (1.0, np.ones(2)), (np.ones(2), np.ones(2)), (np.ones(2), np.ones((2, 2))),
            _P(1.0, np.ones(2)), _Q(1.0, np.ones(2)), _P2(1.0, np.ones(2)), _P(np.ones(2), np.ones(2)), (),
            ((1.0,), (np.ones(1), 2)), np.zeros(2, dtype="f8,f8"), np.zeros(2, dtype="i8,i8"),
            np.zeros(2, dtype=np.dtype("f8,f8", align=True)), np.zeros(3, dtype=">f8"), np.zeros(3, dtype="<f8")]


def _typeable(v) -> bool:
    try:
        numba.typeof(v)
    except Exception:   # (numba refuses e.g. a big-endian array: nothing to compare)
        return False
    return True


def test_equal_type_keys_mean_equal_numba_types():
    """type_key decides whether a compiled variant may take an argument: equal keys must mean
    the same numba type (or the compiled unboxing would read the wrong memory)."""
    vals = [v for v in _values() if _typeable(v)]
    keys = [_aot.type_key(v) for v in vals]
    types = [numba.typeof(v) for v in vals]
    for i in range(len(vals)):
        for j in range(len(vals)):
            if keys[i] == keys[j]:
                assert types[i] == types[j], (vals[i], vals[j])
    # and the distinctions numba makes are all seen
    assert len(set(map(str, types))) <= len(set(map(repr, keys)))


def test_unsupported_values_match_nothing():
    class Sub(np.ndarray):
        pass

    for v in (object(), "text", 1 << 70, np.zeros(2, dtype="f8,f8"), np.ones(2).view(Sub), np.datetime64(1, "s")):
        k = _aot.type_key(v)
        assert k != k and k != _aot.type_key(v)
        assert not _aot._supported(_aot.args_key((1.0, v)))
    assert _aot._supported(_aot.args_key((1.0, np.ones(2), (np.ones(3), 2))))


def test_the_key_is_recomputed_after_an_in_place_change():
    """An array in a (cached) tuple can change shape and dtype in place: the key must follow."""
    a = np.ones(4)
    t = (a, 1.0)
    k1 = _aot.type_key(t)
    a.shape = (2, 2)
    assert _aot.type_key(t) != k1
    a.dtype = np.int64
    assert _aot.type_key(t)[1][0][0] == np.dtype(np.int64).str


def test_a_deferred_kernel_copies_without_recursion():
    import copy

    from flexpin import _jit

    d = _jit.Deferred(lambda x: x, "njit", {})
    assert copy.copy(d).py_func is d.py_func


# ---------------------------------------------------------------------------- deferred numba
def _python(code: str, **env) -> subprocess.CompletedProcess:
    e = dict(os.environ, **env)
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=e, timeout=900)


def test_kernel_modules_import_without_numba_and_compile_on_first_call():
    r = _python(
        "import sys, numpy as np\n"
        "import flexpin, flexpin._chain_kernel, flexpin._kernels, flexpin._mu_tip_kernel, flexpin._closed_loop_kernel as ck\n"
        "assert 'numba' not in sys.modules, 'numba imported'\n"
        "import flexpin._kernels as K\n"
        "R = np.eye(3); p = np.arange(3.0)\n"
        "rho = K.rho_of(R, p)\n"
        "assert 'numba' in sys.modules\n"
        "from numba.core.registry import CPUDispatcher\n"
        "assert isinstance(ck.integrate, CPUDispatcher) and isinstance(ck.chain_state_terms, CPUDispatcher)\n"
        "assert isinstance(K.rho_of, CPUDispatcher)\n"
        "print(rho.tolist())\n")
    assert r.returncode == 0, r.stderr
    assert_allclose(json.loads(r.stdout.strip()), [0, 1, 2, 0, 0, 0], atol=0)


# ---------------------------------------------------------------------------- the callback
def test_an_exception_in_the_derivative_pass_reaches_the_caller(monkeypatch):
    S = importlib.import_module("flexpin.simulate")

    arm = flexpin.srms(payload=flexpin.Payload.paper())
    traj = flexpin.CycloidalTrajectory.paper(arm.rigid)
    calls = [0]
    real = S._pinocchio_derivatives_fine

    def failing(*a):
        calls[0] += 1
        if calls[0] > 5:
            raise KeyboardInterrupt("stop")
        return real(*a)

    monkeypatch.setattr(S, "_pinocchio_derivatives_fine", failing)
    with pytest.raises(KeyboardInterrupt, match="stop"):
        S.simulate(arm, flexpin.JointPDController(traj, 2e5, 2e6), 1.0)
    assert calls[0] == 6
    assert not S._DERIVATIVE_PASSES


def test_the_derivative_matrices_are_shared_not_copied(monkeypatch):
    """∂RNEA/∂q and ∂RNEA/∂q̇ reach the kernel as Pinocchio's own matrices (rewritten in place at
    every pass); a pass whose matrices moved stops the run with an explanation, not garbage."""
    S = importlib.import_module("flexpin.simulate")

    arm = flexpin.srms(payload=flexpin.Payload.paper())
    traj = flexpin.CycloidalTrajectory.paper(arm.rigid)
    x0 = np.zeros(2 * arm.nq)
    ent = S._DerivativeIO(arm, x0, np.zeros(arm.nq))
    assert ent.shared is not None
    assert ent.io[1].ctypes.data == ent.shared[0] and ent.io[2].ctypes.data == ent.shared[1]
    real = S._pinocchio_derivatives_fine
    calls = [0]

    def moved(*a):
        calls[0] += 1
        out = real(*a)
        return (out[0].copy(), out[1].copy(), *out[2:]) if calls[0] > 3 else out

    monkeypatch.setattr(S, "_pinocchio_derivatives_fine", moved)
    with pytest.raises(RuntimeError, match="moved its RNEA-derivative matrices"):
        S.simulate(arm, flexpin.JointPDController(traj, 2e5, 2e6), 1.0)
    assert not S._DERIVATIVE_PASSES
    assert gc.isenabled()   # (off during the compiled steps only)


def test_the_collector_is_off_only_inside_the_compiled_steps():
    S = importlib.import_module("flexpin.simulate")
    arm = flexpin.srms(payload=flexpin.Payload.paper())
    traj = flexpin.CycloidalTrajectory.paper(arm.rigid)
    seen = []
    res = S.simulate(arm, flexpin.JointPDController(traj, 2e5, 2e6), 1.0, progress=lambda t: seen.append(gc.isenabled()))
    assert res.stats["compiled"] and res.status == "ok"
    assert seen and all(seen) and gc.isenabled()
    gc.disable()
    try:   # a caller's choice is kept
        S.simulate(arm, flexpin.JointPDController(traj, 2e5, 2e6), 0.2)
        assert not gc.isenabled()
    finally:
        gc.enable()


def test_an_escaped_exception_is_recognised_by_its_traceback():
    """Python 3.13's ctypes reports object=None and names the function only in the message."""
    from types import SimpleNamespace

    S = importlib.import_module("flexpin.simulate")
    try:
        S._derivative_pass(-12345)   # (no such run: raises before the function's try)
    except KeyError as exc:
        err = exc
    ent = SimpleNamespace(error=None)
    with S._CallbackErrors(ent):
        sys.unraisablehook(SimpleNamespace(object=None, exc_value=err, exc_traceback=err.__traceback__,
                                           err_msg="Exception ignored on calling ctypes callback function"))
    assert ent.error is err


def test_an_exception_that_escaped_the_callback_is_kept():
    """ctypes hands an exception raised before the callback's ``try`` (a signal handler on its
    first instruction) to sys.unraisablehook: the run keeps it for re-raising."""
    from types import SimpleNamespace

    S = importlib.import_module("flexpin.simulate")

    ent = SimpleNamespace(error=None)
    seen = []

    def keep(u):
        seen.append(u)

    prev = sys.unraisablehook
    sys.unraisablehook = keep
    try:
        with S._CallbackErrors(ent):
            sys.unraisablehook(SimpleNamespace(object=S._derivative_pass, exc_value=KeyboardInterrupt("x")))
            sys.unraisablehook(SimpleNamespace(object=print, exc_value=ValueError("other")))
        assert sys.unraisablehook is keep
    finally:
        sys.unraisablehook = prev
    assert isinstance(ent.error, KeyboardInterrupt)
    assert len(seen) == 1 and isinstance(seen[0].exc_value, ValueError)   # others: the previous hook


# ---------------------------------------------------------------------------- plain reference counts
def _counters(define):
    """(increment, decrement) of ``define`` (numba's ``_define_atomic_inc_dec`` or
    :func:`flexpin._aot.plain_inc_dec`) compiled by LLVM, as ctypes functions of an int64*."""
    import ctypes

    import llvmlite.binding as llvm
    from llvmlite import ir

    llvm.initialize_native_target()
    llvm.initialize_native_asmprinter()
    mod = ir.Module(name="counts")
    mod.triple = llvm.get_process_triple()
    define(mod, "add", "monotonic")
    define(mod, "sub", "monotonic")
    target = llvm.Target.from_default_triple().create_target_machine()
    engine = llvm.create_mcjit_compiler(llvm.parse_assembly(str(mod)), target)
    engine.finalize_object()
    proto = ctypes.CFUNCTYPE(ctypes.c_int64, ctypes.POINTER(ctypes.c_int64))
    fns = [proto(engine.get_function_address(f"nrt_atomic_{op}")) for op in ("add", "sub")]
    return engine, fns


def test_plain_reference_counts_count_as_numbas_atomic_ones():
    """The module's non-atomic NRT counters (``_PlainRefcounts``) store and return the new count,
    as numba's atomic ones do — NRT_decref frees an array when the returned count is 0 (numba's
    own non-atomic switch returns the old count, which would never free)."""
    from numba.core.runtime import nrtdynmod
    import ctypes

    keep = []
    results = {}
    for name, define in (("atomic", nrtdynmod._define_atomic_inc_dec), ("plain", _aot.plain_inc_dec)):
        engine, (inc, dec) = _counters(define)
        keep.append(engine)
        c = ctypes.c_int64(1)
        seen = [inc(ctypes.byref(c)), c.value, inc(ctypes.byref(c)), dec(ctypes.byref(c)), dec(ctypes.byref(c)),
                c.value, dec(ctypes.byref(c)), c.value]
        results[name] = seen
    assert results["atomic"] == [2, 2, 3, 2, 1, 1, 0, 0]
    assert results["plain"] == results["atomic"]


def test_the_build_uses_plain_counts_only_while_it_compiles():
    """The patch of numba's runtime generator lasts the compile only, an exception included."""
    from numba.core.runtime import nrtdynmod

    orig = nrtdynmod._define_atomic_inc_dec
    with _aot._PlainRefcounts():
        assert nrtdynmod._define_atomic_inc_dec is _aot.plain_inc_dec
    assert nrtdynmod._define_atomic_inc_dec is orig
    with pytest.raises(ZeroDivisionError), _aot._PlainRefcounts():
        1 / 0
    assert nrtdynmod._define_atomic_inc_dec is orig


# ---------------------------------------------------------------------------- the module itself
@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """The ahead-of-time module built into a temporary folder (about 30 s of compilation, plus
    the just-in-time kernels of its recording run when numba's cache is cold)."""
    folder = tmp_path_factory.mktemp("aot")
    old = os.environ.get("FLEXPIN_AOT")
    os.environ["FLEXPIN_AOT"] = "1"
    try:
        path = _aot.build(folder)
    finally:
        os.environ["FLEXPIN_AOT"] = old if old is not None else "0"
        _aot.reset()
    return folder, path


def test_build_writes_the_module_and_its_manifest(built):
    folder, path = built
    assert path.is_file() and path.parent == folder and path.name.startswith(_aot.PREFIX)
    man = path.with_suffix("").with_suffix(".manifest")
    assert man.is_file()
    names = {f.name for f in folder.iterdir()}
    assert names == {path.name, man.name}   # no temporary files left
    import pickle

    manifest = pickle.loads(man.read_bytes())
    for entry in [("_closed_loop_kernel", "integrate"), ("_closed_loop_kernel", "closed_loop_f"),
                  ("_closed_loop_kernel", "sample_outputs"), ("_kernels", "rho_rates_of")]:
        assert entry in manifest


def _adaptive_kargs():
    """(arm, packed arguments of the compiled closed loop) of the paper's adaptive run."""
    from flexpin.simulate import _as_controller, _ClosedLoop

    arm = flexpin.srms(payload=flexpin.Payload.paper())
    traj = flexpin.CycloidalTrajectory.paper(arm.rigid)
    gains = flexpin.PaperGains.design(arm.payload, traj)
    ctrl = flexpin.make_controller("adaptive", arm.rigid, traj, gains, a=arm.payload.params)
    return arm, _ClosedLoop(arm, _as_controller(ctrl)).use_compiled(ctrl._law_data())


def test_the_module_computes_what_numba_computes(built, monkeypatch):
    """One closed-loop evaluation through the ahead-of-time module equals numba's to the last
    bit; an argument of another type is served by numba's dispatcher."""
    folder, _ = built
    arm, kargs = _adaptive_kargs()
    rng = np.random.default_rng(3)
    q, v = random_state(arm, rng, theta_scale=0.05, elastic_energy=10.0, rate=0.02)
    q[:arm.n_joints] += 0.2
    x = np.concatenate([q, v, arm.payload.params * 0.5])
    import flexpin._closed_loop_kernel as ck

    jit = ck.closed_loop_f(*kargs, 0.7, x)
    monkeypatch.setenv("FLEXPIN_AOT", "1")
    _aot.reset(folder)
    try:
        km = _aot.kernels("_closed_loop_kernel")
        entry = km.closed_loop_f
        assert isinstance(entry, _aot._Entry) and entry._variants
        assert _aot.args_key((*kargs, 0.7, x)) in entry._variants
        aot = entry._variants[_aot.args_key((*kargs, 0.7, x))](*kargs, 0.7, x)
        for a, b in zip(aot, jit):
            assert_array_equal(a, b)
        x_ro = x.copy()
        x_ro.flags.writeable = False   # another numba type: not a recorded variant, served just in time
        assert _aot.args_key((*kargs, 0.7, x_ro)) not in entry._variants
        # bound(): the function for these argument types, without the key at every call — the
        # compiled variant while numba is not in use in the process, numba's dispatcher once it is
        monkeypatch.setattr(_aot._jit, "_REAL", [False])
        assert _aot.bound(entry, *kargs, 0.7, x) is entry._variants[_aot.args_key((*kargs, 0.7, x))]
        assert _aot.bound(entry, *kargs, 0.7, x_ro) is entry.jit
        monkeypatch.setattr(_aot._jit, "_REAL", [True])
        assert _aot.bound(entry, *kargs, 0.7, x) is entry.jit
        assert _aot.bound(ck.closed_loop_f, *kargs, 0.7, x) is ck.closed_loop_f   # numba's own: itself
        for a, b in zip(entry(*kargs, 0.7, x_ro), jit):
            assert_array_equal(a, b)
    finally:
        _aot.reset()


@pytest.mark.skipif(not Path("/proc/self/statm").exists(), reason="reads the resident size from /proc")
def test_the_module_frees_what_it_allocates(built, monkeypatch):
    """With its plain reference counts the module still frees every array: 20 000 closed-loop
    evaluations (each ~95 arrays inside, 7 returned, ~20 kB) leave the process's resident memory
    within 30 MB of where it was (built with numba's old-count variant instead, it grew by
    720 MB: measured)."""
    folder, _ = built
    arm, kargs = _adaptive_kargs()
    x = np.concatenate([np.zeros(2 * arm.nq), arm.payload.params * 0.5])
    monkeypatch.setenv("FLEXPIN_AOT", "1")
    _aot.reset(folder)
    try:
        entry = _aot.kernels("_closed_loop_kernel").closed_loop_f
        f = entry._variants[_aot.args_key((*kargs, 0.7, x))]

        def rss() -> int:
            return int(Path("/proc/self/statm").read_text().split()[1]) * os.sysconf("SC_PAGE_SIZE")

        for _ in range(2000):
            f(*kargs, 0.7, x)
        before = rss()
        for _ in range(20000):
            out = f(*kargs, 0.7, x)
        grown = rss() - before
        assert np.all(np.isfinite(out[0]))
        assert grown < 30e6, grown
    finally:
        _aot.reset()


def test_a_command_with_the_module_runs_without_numba(built, tmp_path):
    """``flexpin run`` in a new process with the module: no numba at all, and the result file
    equal to a run on numba's just-in-time kernels."""
    folder, _ = built
    code = ("import sys, flexpin.cli as C\n"
            "rc = C.main(['run', '--controller', 'adaptive', '--t-final', '3', '--out', sys.argv[1], '--quiet'])\n"
            "print('numba' in sys.modules, rc)\n")
    fallback = ("import sys, numpy as np, pinocchio as pin, flexpin\n"
                "from flexpin._aot import kernels, loaded_module\n"
                "kin = flexpin.srms(flexible=False).rigid\n"
                "th = np.full(6, 0.1)\n"
                "pin.forwardKinematics(kin.model, kin.data, th, th, th)\n"
                "M = pin.updateFramePlacement(kin.model, kin.data, kin.ee_id)\n"
                "nu = pin.getFrameVelocity(kin.model, kin.data, kin.ee_id, pin.LOCAL).vector\n"
                "nud = pin.getFrameAcceleration(kin.model, kin.data, kin.ee_id, pin.LOCAL).vector\n"
                "K = kernels('_kernels')\n"
                "a = K.rho_rates_of(M.rotation, M.translation, nu, nud)\n"   # the recorded types: compiled ahead
                "print(loaded_module() is not None, 'numba' in sys.modules)\n"
                "Rr = np.array(M.rotation); Rr.flags.writeable = False\n"   # another numba type: numba serves it
                "b = K.rho_rates_of(Rr, M.translation, nu, nud)\n"
                "print('numba' in sys.modules, all(np.array_equal(x, y) for x, y in zip(a, b)))\n")
    env = dict(os.environ, FLEXPIN_AOT="1", FLEXPIN_AOT_DIR=str(folder))
    r = subprocess.run([sys.executable, "-c", code, str(tmp_path / "aot")], capture_output=True, text=True,
                       env=env, timeout=900)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split()[-2:] == ["False", "0"], r.stdout + r.stderr
    r = subprocess.run([sys.executable, "-c", fallback], capture_output=True, text=True, env=env, timeout=900)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["True", "False", "True", "True"], r.stdout + r.stderr
    env0 = dict(os.environ, FLEXPIN_AOT="0")
    r = subprocess.run([sys.executable, "-c", code, str(tmp_path / "jit")], capture_output=True, text=True,
                       env=env0, timeout=900)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split()[-2:] == ["True", "0"]
    a = np.load(tmp_path / "aot" / "adaptive_15000kg.npz")
    b = np.load(tmp_path / "jit" / "adaptive_15000kg.npz")
    for k in ("t", "q", "v", "z", "tau", "tip_pose"):
        assert_array_equal(a[k], b[k])


def test_a_stale_or_damaged_module_is_not_loaded(built, tmp_path, monkeypatch):
    folder, path = built
    monkeypatch.setenv("FLEXPIN_AOT", "1")
    # another key (an edited kernel, another numba or CPU): not looked at
    other = tmp_path / "other"
    other.mkdir()
    (other / (path.name.replace(_aot.module_key(), "0" * 20))).write_bytes(path.read_bytes())
    _aot.reset(other)
    try:
        assert _aot.loaded_module() is None
        # a damaged file under the right name: a warning, and numba's kernels do the work
        bad = tmp_path / "bad"
        bad.mkdir()
        (bad / path.name).write_bytes(b"not an extension module")
        man = path.with_suffix("").with_suffix(".manifest")
        (bad / man.name).write_bytes(man.read_bytes())
        _aot.reset(bad)
        with pytest.warns(UserWarning, match="flexpin compile"):
            assert _aot.loaded_module() is None
    finally:
        _aot.reset()


def test_a_failed_build_is_recorded_and_not_retried_after_every_command(monkeypatch, tmp_path):
    monkeypatch.setenv("FLEXPIN_AOT", "1")
    monkeypatch.setenv("FLEXPIN_AOT_DIR", str(tmp_path / "aot"))
    calls = []

    def no_compiler(folder):
        calls.append(folder)
        raise _aot.BuildError("numba cannot compile ahead of time here (no C compiler)")

    monkeypatch.setattr(_aot, "_preflight", no_compiler)
    _aot.reset()
    try:
        with pytest.raises(_aot.BuildError, match="no C compiler"):
            _aot.ensure_built()
        failed = _aot._failed_path(_aot.module_path())
        assert failed.is_file() and "no C compiler" in failed.read_text()
        assert not (tmp_path / "aot" / f"{_aot.PREFIX}building.lock").exists()
        assert _aot.ensure_built() is None and len(calls) == 1   # not tried again
        with pytest.raises(_aot.BuildError):
            _aot.locked_build()                                  # flexpin compile retries
        assert len(calls) == 2
    finally:
        _aot.reset()


def test_after_a_command_a_build_problem_is_one_line_and_keeps_the_exit_code(monkeypatch, capsys):
    from flexpin import cli

    def boom(log=None):
        raise OSError("disk full")

    monkeypatch.setattr(_aot, "ensure_built", boom)
    args = SimpleNamespace(command="run", view=False)
    assert cli._after_command(args, 0) == 0
    assert "ahead-of-time build failed (OSError: disk full)" in capsys.readouterr().err


def test_disabled_means_neither_used_nor_built(monkeypatch, tmp_path):
    monkeypatch.setenv("FLEXPIN_AOT", "0")
    monkeypatch.setenv("FLEXPIN_AOT_DIR", str(tmp_path))
    assert not _aot.enabled()
    assert _aot.ensure_built() is None
    assert list(Path(tmp_path).iterdir()) == []
