"""Ahead-of-time compiled kernels: a ``flexpin`` command without numba's start-up.

Loading numba's just-in-time kernels from its on-disk cache costs a new process ~0.8 s before
the first step (measured: importing numba 0.2 s, its initialisation on the first compiled call
0.3 s, unpacking each cached entry point 0.07 s; ``flexpin run --controller adaptive`` takes
1.8 s, its 30 s run ~0.6 s of it).  This module compiles the same kernels, with the argument types
of the paper's runs, into one C extension (numba's ``pycc``) that imports in milliseconds and
does not initialise numba (the same command: 1.0 s).

* :func:`build` runs a short version of ``flexpin reproduce`` in this process with every call
  through :func:`kernels` recorded (function, argument types), then compiles those entry points
  into ``flexpin_aot_<key>`` beside numba's cache (``flexpin/__pycache__``).  The key hashes the
  kernel sources, numba's version and the CPU, so an edit of a kernel, another numba or another
  machine never loads a stale module.  Its arrays' reference counts are not atomic
  (:class:`_PlainRefcounts`: its kernels run under the GIL; ~10 % of a step).
* :func:`kernels` gives the Python call sites a kernel module whose entry points call the
  ahead-of-time version when the arguments have the recorded types (:func:`type_key`, checked
  at every call: the compiled wrappers would crash, not raise, on others) and numba's
  just-in-time dispatcher otherwise (another arm, a Python controller, no module built).

``FLEXPIN_AOT=0`` turns both off (the tests do, but for their own checks of this module);
``FLEXPIN_AOT_DIR`` puts the module elsewhere.
"""
from __future__ import annotations

import functools
import hashlib
import importlib
import importlib.machinery
import importlib.util
import os
import pickle
import shutil
import sys
import tempfile
import time
import warnings
from pathlib import Path
from typing import Any, Callable

import numpy as np

from . import _jit
from ._jit_cache import sources_digest

PACKAGE_DIR = Path(__file__).parent
PREFIX = "flexpin_aot_"


# ============================================================================ argument types
class _Unsupported:
    """The key of a value the ahead-of-time kernels never take: equal to nothing, itself included."""

    __slots__ = ()

    def __eq__(self, other):
        return False

    def __hash__(self):
        return id(self)


_PLAIN_KINDS = frozenset("biufc")


def type_key(x: Any):
    """A hashable description of ``x`` that fixes its numba type: an array's dtype, dimensions,
    layout, writeable and aligned flags; a tuple's class and elements; a scalar's kind.  Any
    value outside those (structured dtypes, array subclasses, objects, huge ints) gets an
    :class:`_Unsupported` key that matches nothing, so numba's dispatcher serves it.

    Computed at every call, not cached: an array's shape, dtype and strides can be changed in
    place, and the compiled wrappers read memory as the recorded type says (a stale key would
    crash the process, not raise)."""
    t = type(x)
    if t is np.ndarray:
        dt = x.dtype
        if dt.kind not in _PLAIN_KINDS or dt.fields is not None or dt.subdtype is not None:
            return _Unsupported()
        f = x.flags
        return (dt.str, x.ndim, "C" if f.c_contiguous else ("F" if f.f_contiguous else "A"),
                f.writeable, f.aligned)
    if t is float:
        return "f8"
    if t is bool:
        return "?"
    if t is int:
        return "i8" if -(1 << 63) <= x < (1 << 63) else _Unsupported()
    if isinstance(x, np.generic):
        dt = x.dtype
        return ("s", dt.str) if dt.kind in _PLAIN_KINDS and type(x) is dt.type else _Unsupported()
    if isinstance(x, tuple):
        return (t, tuple(type_key(e) for e in x))   # (the class itself: namedtuples of the same name differ)
    return _Unsupported()


def args_key(args: tuple):
    return tuple(type_key(a) for a in args)


def _supported(key) -> bool:
    if isinstance(key, _Unsupported):
        return False
    if isinstance(key, tuple):
        return all(_supported(k) for k in key)
    return True


# ============================================================================ location
#: flexpin modules whose source is compiled into the kernels besides the kernel modules
#: (kinematics: EULER_SINGULAR_COS), and the two that decide how they are built and called
KEYED_MODULES = ("kinematics", "_jit", "_aot")


@functools.lru_cache(maxsize=1)
def module_key() -> str:
    """A hash of everything the compiled module depends on: the kernel sources (and
    :data:`KEYED_MODULES`), numba's, llvmlite's, numpy's and Python's versions, and the CPU
    (its model and instruction-set flags, and numba's CPU overrides); computed once per process
    (a command asks for it three times)."""
    h = hashlib.sha256()
    h.update(sources_digest(PACKAGE_DIR).encode())
    for m in KEYED_MODULES:
        f = PACKAGE_DIR / f"{m}.py"
        h.update(f.read_bytes() if f.is_file() else b"")
    h.update(_version_of("numba").encode())
    h.update(_version_of("llvmlite").encode())
    h.update(np.__version__.encode())
    h.update(sys.version.encode())
    h.update(_cpu_id().encode())
    return h.hexdigest()[:20]


def _cpu_id() -> str:
    """platform.machine(), on Linux the first CPU's model and feature flags, and numba's
    NUMBA_CPU_NAME / NUMBA_CPU_FEATURES (llvmlite's host-CPU query costs a 50 ms import of LLVM:
    not at every start)."""
    import platform

    ident = platform.machine() + "|" + platform.processor()
    ident += "|" + os.environ.get("NUMBA_CPU_NAME", "") + "|" + os.environ.get("NUMBA_CPU_FEATURES", "")
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            for line in f:
                if line.startswith(("flags", "Features", "model name", "CPU part")):
                    ident += "|" + line.strip()
                if line.strip() == "":
                    break   # (the first CPU's block is enough)
    except OSError:
        pass
    return ident


def _dist_infos(package: str) -> tuple[Path | None, list[str]]:
    """(the installed package's folder, the names of the ``.dist-info`` folders beside it)."""
    spec = importlib.util.find_spec(package)
    if spec is None or not spec.origin:
        return None, []
    pkg = Path(spec.origin).parent
    return pkg, [p.name for p in sorted(pkg.parent.glob(f"{package}-*.dist-info"))]


def _version_of(package: str) -> str:
    """An installed package's version file, hashed with its ``.dist-info`` names
    (importlib.metadata costs 10 ms to import): changes with any reinstall of another version."""
    pkg, parts = _dist_infos(package)
    if pkg is None:
        return "none"
    v = pkg / "_version.py"
    parts.append(hashlib.sha256(v.read_bytes()).hexdigest() if v.is_file() else str((pkg / "__init__.py").stat().st_mtime_ns))
    return "|".join(parts)


def _numba_release() -> str:
    names = _dist_infos("numba")[1]
    return names[-1][len("numba-"):-len(".dist-info")] if names else "(unknown version)"


def cache_dir() -> Path:
    """Where the module is built and looked for: ``$FLEXPIN_AOT_DIR`` if set (e.g. for a
    read-only install), else beside numba's cache of the kernels (``flexpin/__pycache__``)."""
    d = os.environ.get("FLEXPIN_AOT_DIR", "").strip()
    return Path(d).expanduser() if d else PACKAGE_DIR / "__pycache__"


def module_path(key: str | None = None, folder: Path | None = None) -> Path:
    """The extension file of the ahead-of-time module for ``key`` (default: this build's)."""
    key = key or module_key()
    return Path(folder or cache_dir()) / f"{PREFIX}{key}{importlib.machinery.EXTENSION_SUFFIXES[0]}"


def _manifest_path(path: Path) -> Path:
    return path.with_name(path.name.split(".", 1)[0] + ".manifest")


def _failed_path(path: Path) -> Path:
    return path.with_name(path.name.split(".", 1)[0] + ".failed")


def enabled() -> bool:
    return os.environ.get("FLEXPIN_AOT", "1").strip().lower() not in ("0", "no", "off", "false")


# ============================================================================ loading
class _State:
    loaded = False
    module = None          # the extension module, or None
    manifest: dict = {}    # (kernel module, function) -> {args_key: export name}
    recording: dict | None = None   # during build(): (kernel module, function) -> {args_key: numba types}
    folder: Path | None = None      # load from here instead of cache_dir() (tests)
    error: str | None = None        # why the module found there did not load


def _open(path: Path):
    """(module, manifest) of the files at ``path``; raises when missing, damaged or mismatched
    (every export the manifest names must be in the module: the names hash the types)."""
    manifest = pickle.loads(_manifest_path(path).read_bytes())
    name = path.name.split(".", 1)[0]
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    missing = [e for v in manifest.values() for e in v.values() if not hasattr(mod, e)]
    if missing:
        raise ImportError(f"{path.name} lacks {missing[0]} (the manifest is of another build)")
    return mod, manifest


def _load() -> None:
    if _State.loaded:
        return
    _State.loaded = True
    if not enabled():
        return
    try:
        path = module_path(folder=_State.folder)
        if not (path.is_file() and _manifest_path(path).is_file()):
            return
        mod, manifest = _open(path)
    except Exception as exc:   # noqa: BLE001  (a damaged file: the just-in-time kernels do the work)
        _State.error = f"{type(exc).__name__}: {exc}"
        warnings.warn(f"flexpin: ignoring the ahead-of-time kernels ({_State.error}); `flexpin compile` "
                      "rebuilds them", stacklevel=2)
        return
    _State.module, _State.manifest = mod, manifest


def loaded_module():
    """The ahead-of-time extension module in use, or None."""
    _load()
    return _State.module


def ready() -> bool:
    """True when this build's module is in place and loads."""
    _load()
    return _State.module is not None


def reset(folder: Path | None = None) -> None:
    """Forget the loaded module (the next call loads again, from ``folder`` if given)."""
    _State.loaded, _State.module, _State.manifest, _State.folder, _State.error = False, None, {}, folder, None
    _forget_entries()


# ============================================================================ call sites
class _Entry:
    """One kernel entry point: the ahead-of-time function for recorded argument types, numba's
    dispatcher for any other, and for every call once numba is in use in this process (a
    Python-path controller, another arm): numba then checks the types in C, where the key of
    the packed chain and law costs 20–70 µs in Python."""

    __slots__ = ("_km", "_name", "_variants")

    def __init__(self, km: "KernelModule", name: str, variants: dict):
        self._km, self._name, self._variants = km, name, variants

    def __call__(self, *args):
        rec = _State.recording
        if rec is not None:
            from numba import typeof

            key = args_key(args)
            if _supported(key):
                rec.setdefault((self._km._name, self._name), {})[key] = tuple(typeof(a) for a in args)
        elif not _jit._REAL[0]:   # (once numba is in use here, its own dispatch is as fast and checks in C)
            f = self._variants.get(args_key(args))
            if f is not None:
                return f(*args)
        return getattr(self._km._jit(), self._name)(*args)

    def bound(self, *args):
        """The function that serves arguments of the types of ``args``: for a caller that then
        makes many calls with arguments of exactly those types (the kernel's own outputs, say)
        without paying for the key at every call."""
        if _State.recording is None and not _jit._REAL[0]:
            f = self._variants.get(args_key(args))
            if f is not None:
                return f
        return self if _State.recording is not None else self.jit

    @property
    def jit(self):
        """numba's dispatcher of this entry point."""
        return getattr(self._km._jit(), self._name)


def bound(fn, *args):
    """``fn.bound(*args)`` for an entry point of :func:`kernels`, ``fn`` itself for numba's
    dispatcher (which checks the types in C)."""
    return fn.bound(*args) if isinstance(fn, _Entry) else fn


class KernelModule:
    """A flexpin kernel module as the Python call sites see it (see :func:`kernels`): functions
    are :class:`_Entry` objects, anything else (constants, NamedTuples) the module's own."""

    def __init__(self, name: str):
        self._name = name

    def _jit(self):
        return importlib.import_module(f"flexpin.{self._name}")

    def __getattr__(self, attr: str):
        if attr.startswith("__"):
            raise AttributeError(attr)
        _load()
        variants = _State.manifest.get((self._name, attr))
        if variants is not None and _State.module is not None:
            value = _Entry(self, attr, {k: getattr(_State.module, e) for k, e in variants.items()})
        else:
            value = getattr(self._jit(), attr)   # numba's dispatcher (or a constant, a class)
            if _State.recording is not None and hasattr(value, "py_func"):
                value = _Entry(self, attr, {})
        self.__dict__[attr] = value
        return value


_KERNEL_MODULES: dict = {}


def _forget_entries() -> None:
    """Drop the entry points the kernel modules looked up (after the loaded module changed)."""
    for name, km in _KERNEL_MODULES.items():
        km.__dict__.clear()
        km.__dict__["_name"] = name


def kernels(name: str) -> KernelModule:
    """The kernel module ``flexpin.<name>`` for a Python call site (e.g. ``kernels("_kernels")``)."""
    km = _KERNEL_MODULES.get(name)
    if km is None:
        km = _KERNEL_MODULES[name] = KernelModule(name)
    return km


# ============================================================================ building
def _workload(folder: Path) -> None:
    """The calls whose argument types the module is compiled for: ``flexpin reproduce`` (the
    three controllers, the payload sweep, the diagnostics, figures, report) and ``flexpin run``'s
    scenario path, shortened to 0.3 s of simulated time."""
    from . import experiment, scenario

    experiment.reproduce(folder / "reproduce", t_final=0.3, jobs=1, progress=False)
    for kind in ("pd", "fixed", "adaptive"):
        sc = scenario.load_scenario("paper", {"controller": {"kind": kind}, "t_final": 0.3})
        scenario.run(sc, out=folder / "run")


class BuildError(RuntimeError):
    """The module could not be built (the just-in-time kernels keep working)."""


def _preflight(folder: Path):
    """numba's pycc, a C compiler and a writable ``folder``, checked before the recording run;
    returns pycc's CC class."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            from numba.pycc import CC
            from numba.pycc.platform import Toolchain

            Toolchain()   # (raises without a working C compiler)
        except Exception as exc:   # noqa: BLE001  (ImportError, distutils/setuptools missing, no compiler)
            raise BuildError(f"numba {_numba_release()} cannot compile ahead of time here "
                             f"({type(exc).__name__}: {str(exc).strip().splitlines()[0] if str(exc).strip() else ''}); "
                             "it needs numba.pycc, setuptools and a C compiler") from exc
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=folder, prefix=f"{PREFIX}probe_"):
            pass
    except OSError as exc:
        raise BuildError(f"cannot write the module into {folder} ({exc.strerror or exc}); "
                         "set FLEXPIN_AOT_DIR to a writable folder") from exc
    return CC


class _HostTarget:
    """During the build: pycc compiles for the host CPU's own features (numba's just-in-time
    target, NUMBA_CPU_NAME / NUMBA_CPU_FEATURES included), not for the default features of its
    model name, which a virtual machine may have masked."""

    def __enter__(self):
        from numba.core import codegen

        self.cls = codegen.AOTCPUCodegen
        self.orig = self.cls._customize_tm_features
        self.cls._customize_tm_features = lambda cg: cg._get_host_cpu_features()
        return self

    def __exit__(self, *exc):
        self.cls._customize_tm_features = self.orig
        return False


class _PlainRefcounts:
    """During the build: the module's reference counts of its arrays (numba's ``NRT_incref`` /
    ``NRT_decref``, which pycc compiles into the module) are a plain load, add and store instead
    of an atomic read-modify-write.

    Why it is safe: every entry point of this module holds the GIL while it runs (pycc compiles
    the exports with its own default flags, ``release_gil`` False, whatever the kernels'
    options), so no two threads ever run its code at once; the C runtime that releases an array
    handed to Python also runs under the GIL.
    Numba's just-in-time kernels keep their atomic counts.  Why: a step of the paper's PD run
    makes ~3 900 increments and ~5 000 decrements (counted with perf probes), and the atomic
    ones cost ~10 % of its time (measured: 0.62 → 0.56 s for the 30 s run, identical results).
    Numba's own switch for this (``nrtdynmod._disable_atomicity``) returns the count before the
    decrement, so ``NRT_decref`` would never free: not used."""

    def __enter__(self):
        from numba.core.registry import cpu_target
        from numba.core.runtime import nrtdynmod, rtsys

        rtsys.initialize(cpu_target.target_context)   # (the just-in-time runtime first: atomic)
        self.mod = nrtdynmod
        self.orig = nrtdynmod._define_atomic_inc_dec
        nrtdynmod._define_atomic_inc_dec = plain_inc_dec
        return self

    def __exit__(self, *exc):
        self.mod._define_atomic_inc_dec = self.orig
        return False


def plain_inc_dec(module, op: str, ordering: str = "monotonic"):
    """``nrt_atomic_<op>`` (op "add" or "sub") for ``module``: ``*p = *p ± 1``, returning the new
    count — the signature and result of numba's ``nrtdynmod._define_atomic_inc_dec``, without the
    atomicity (``ordering`` is accepted and unused), see :class:`_PlainRefcounts`."""
    from llvmlite import ir
    from numba.core.runtime import nrtdynmod

    word = nrtdynmod._word_type
    fn = ir.Function(module, ir.FunctionType(word, [word.as_pointer()]), name=f"nrt_atomic_{op}")
    [ptr] = fn.args
    b = ir.IRBuilder(fn.append_basic_block())
    new = getattr(b, op)(b.load(ptr), ir.Constant(word, 1))
    b.store(new, ptr)
    b.ret(new)
    return fn


def _export_name(mod_name: str, fn: str, argtypes) -> str:
    """The export's name: the function and a hash of its argument types (a manifest paired
    with a module of another build then fails the check in :func:`_open`, not at a call)."""
    return f"{mod_name.strip('_')}__{fn}__{hashlib.sha256(repr(argtypes).encode()).hexdigest()[:16]}"


def build(folder: Path | None = None, *, log: Callable[[str], None] | None = None) -> Path:
    """Compile the ahead-of-time module (see the module docstring) into ``folder`` (default:
    :func:`cache_dir`).  In flexpin's own cache folder, modules of other keys are removed.

    Returns
    -------
    Path
        The extension file written.

    Raises
    ------
    BuildError
        No pycc, setuptools or C compiler, an unwritable folder, a failed compilation: the
        just-in-time kernels keep working.
    """
    log = log or (lambda s: None)
    folder = Path(folder or cache_dir())
    CC = _preflight(folder)
    key = module_key()
    target = module_path(key, folder)
    t0 = time.perf_counter()
    saved = (_State.loaded, _State.module, _State.manifest)
    _State.loaded, _State.module, _State.manifest = True, None, {}   # record the just-in-time calls
    _State.recording = {}
    _forget_entries()
    try:
        with tempfile.TemporaryDirectory(prefix="flexpin_aot_run_") as tmp:
            _workload(Path(tmp))
        recorded = _State.recording
    finally:
        _State.recording = None
        _State.loaded, _State.module, _State.manifest = saved
        _forget_entries()
    t1 = time.perf_counter()
    log(f"recorded {sum(len(v) for v in recorded.values())} entry points of {len(recorded)} kernels "
        f"in {t1 - t0:.1f} s")
    manifest: dict = {}
    try:
        with warnings.catch_warnings(), _HostTarget(), _PlainRefcounts():
            warnings.simplefilter("ignore")
            cc = CC(f"{PREFIX}{key}")
            cc.target_cpu = "host"
            for (mod_name, fn), sigs in sorted(recorded.items()):
                disp = getattr(importlib.import_module(f"flexpin.{mod_name}"), fn)
                extra = set(disp.targetoptions) - {"cache", "nopython", "boundscheck"}
                if extra:   # pycc compiles an export with its defaults: only plain @njit(cache=True) kernels
                    raise BuildError(f"{mod_name}.{fn} has numba options {sorted(extra)} that pycc would drop")
                for akey, argtypes in sigs.items():
                    cres = disp.overloads.get(argtypes)
                    if cres is None:
                        disp.compile(argtypes)
                        cres = disp.overloads[argtypes]
                    export = _export_name(mod_name, fn, argtypes)
                    cc.export(export, cres.signature.return_type(*argtypes))(disp.py_func)
                    manifest.setdefault((mod_name, fn), {})[akey] = export
            with tempfile.TemporaryDirectory(prefix=f"{PREFIX}build_", dir=folder) as tmp:
                cc.output_dir = tmp
                cc.compile()
                built = Path(tmp) / Path(cc.output_file).name
                man_tmp = Path(tmp) / "manifest"
                man_tmp.write_bytes(pickle.dumps(manifest))
                os.replace(man_tmp, _manifest_path(target))
                os.replace(built, target)   # (last: the loader needs both files)
    except BuildError:
        raise
    except Exception as exc:   # noqa: BLE001  (compiler errors, a full disk, ...)
        raise BuildError(f"the ahead-of-time build failed ({type(exc).__name__}: "
                         f"{str(exc).strip().splitlines()[0] if str(exc).strip() else ''})") from exc
    _failed_path(target).unlink(missing_ok=True)
    if folder == PACKAGE_DIR / "__pycache__":   # (a shared FLEXPIN_AOT_DIR keeps other keys' modules)
        for f in folder.glob(f"{PREFIX}*"):
            if f.is_file() and not f.name.startswith((f"{PREFIX}{key}", f"{PREFIX}building")):
                f.unlink(missing_ok=True)
    log(f"compiled {sum(len(v) for v in manifest.values())} entry points ahead of time in "
        f"{time.perf_counter() - t1:.1f} s -> {target}")
    return target


class _Terminated(BaseException):
    """SIGTERM during a build (raised by the handler :func:`locked_build` installs)."""


def locked_build(log: Callable[[str], None] | None = None, *, announce: str | None = None) -> Path | None:
    """:func:`build` under a lock file in :func:`cache_dir` (one build at a time across
    processes); None when another process holds the lock.  A failure is recorded beside the
    module (``.failed``) so that :func:`ensure_built` does not retry it after every command
    (``flexpin compile`` calls this directly: it retries).  SIGTERM during the build raises
    :class:`_Terminated` after cleaning up.

    Raises
    ------
    BuildError
    """
    import signal

    log = log or (lambda s: None)
    folder = cache_dir()
    target = module_path(folder=folder)
    lock = folder / f"{PREFIX}building.lock"
    try:
        folder.mkdir(parents=True, exist_ok=True)
        for d in folder.glob(f"{PREFIX}build_*"):   # left by a build that was killed
            if d.is_dir() and time.time() - d.stat().st_mtime > 3600:
                shutil.rmtree(d, ignore_errors=True)
        try:
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            if time.time() - lock.stat().st_mtime < 900:
                log(f"another process is building the ahead-of-time kernels ({lock})")
                return None
            os.replace(lock, folder / f"{PREFIX}building.stale")   # (one process wins the takeover)
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        os.close(fd)
    except OSError as exc:
        raise BuildError(f"cannot write into {folder} ({exc.strerror or exc}); set FLEXPIN_AOT_DIR "
                         "to a writable folder") from exc

    def on_term(signum, frame):
        raise _Terminated()

    prev = signal.signal(signal.SIGTERM, on_term) if _main_thread() else None
    try:
        if announce:
            log(announce)
        return build(folder, log=log)
    except BuildError as exc:
        try:
            _failed_path(target).write_text(str(exc) + "\n")
        except OSError:
            pass
        raise
    finally:
        if prev is not None:
            signal.signal(signal.SIGTERM, prev)
        lock.unlink(missing_ok=True)


def _main_thread() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()


def ensure_built(log: Callable[[str], None] | None = None) -> Path | None:
    """Build the module once when it is missing or does not load (after a command's job: see
    :mod:`flexpin.cli`); None when disabled, in place, being built elsewhere, or when an earlier
    build of this key failed (``flexpin compile`` retries).

    Raises
    ------
    BuildError
    """
    if not enabled() or ready():
        return None
    target = module_path()
    if _failed_path(target).is_file():
        return None
    return locked_build(log, announce="compiling the kernels ahead of time, once, so that later commands "
                                      "start without numba's ~0.8 s (about 40 s; FLEXPIN_AOT=0 skips this, "
                                      "`flexpin compile` does it on its own)")
