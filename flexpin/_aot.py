"""Ahead-of-time compiled kernels: a ``flexpin`` command without numba's start-up.

Loading numba's just-in-time kernels from its on-disk cache costs a new process ~1.2 s before
the first step (measured: importing numba 0.2 s, its initialisation on the first compiled call
0.3 s, unpacking each cached entry point 0.07 s; a 30 s paper run then takes ~0.7 s).  This module
compiles the same kernels, with the argument types of the paper's runs, into one C extension
(numba's ``pycc``) that imports in milliseconds and does not initialise numba.

* :func:`build` runs a short version of ``flexpin reproduce`` in this process with every call
  through :func:`kernels` recorded (function, argument types), then compiles those entry points
  into ``flexpin_aot_<key>`` beside numba's cache (``flexpin/__pycache__``).  The key hashes the
  kernel sources, numba's version and the CPU, so an edit of a kernel, another numba or another
  machine never loads a stale module.
* :func:`kernels` gives the Python call sites a kernel module whose entry points call the
  ahead-of-time version when the arguments have the recorded types (:func:`type_key`, checked
  at every call: the compiled wrappers would crash, not raise, on others) and numba's
  just-in-time dispatcher otherwise (another arm, a Python controller, no module built).

``FLEXPIN_AOT=0`` turns both off (the tests do, but for their own checks of this module);
``FLEXPIN_AOT_DIR`` puts the module elsewhere.
"""
from __future__ import annotations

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

from ._jit_cache import sources_digest

PACKAGE_DIR = Path(__file__).parent
PREFIX = "flexpin_aot_"


# ============================================================================ argument types
#: id -> (tuple, its key) of the large tuples seen last (a tuple cannot change; the reference
#: kept here keeps its id from being reused; an array in it could only change its writeable flag)
_TUPLE_KEYS: dict = {}


def type_key(x: Any):
    """A hashable description of ``x`` that fixes the numba type of it (dtype, dimensions,
    layout, writeable and aligned flags of an array; tuple structure and class; scalar kind), or
    an object that matches nothing for a value the ahead-of-time kernels never take."""
    t = type(x)
    if t is np.ndarray:
        f = x.flags
        return (x.dtype.str, x.ndim, "C" if f.c_contiguous else ("F" if f.f_contiguous else "A"),
                f.writeable, f.aligned)
    if t is float:
        return "f8"
    if t is bool:
        return "?"
    if t is int:
        return "i8" if -(1 << 63) <= x < (1 << 63) else object()
    if isinstance(x, np.generic):
        return ("s", x.dtype.str)
    if isinstance(x, tuple):
        hit = _TUPLE_KEYS.get(id(x))
        if hit is not None and hit[0] is x:
            return hit[1]
        k = (t.__module__, t.__qualname__, tuple(type_key(e) for e in x))
        if len(x) > 4:   # (the packed chains and laws: passed at every call, 200 elements deep)
            if len(_TUPLE_KEYS) >= 64:
                _TUPLE_KEYS.clear()
            _TUPLE_KEYS[id(x)] = (x, k)
        return k
    return object()   # (equal to nothing, not even to the key of the same value)


def args_key(args: tuple):
    return tuple(type_key(a) for a in args)


# ============================================================================ location
def module_key() -> str:
    """The kernel sources, numba's version, Python's and the CPU (its instruction-set flags: the
    module is compiled for this CPU) hashed."""
    h = hashlib.sha256()
    h.update(sources_digest(PACKAGE_DIR).encode())
    h.update(_numba_version().encode())
    h.update(sys.version.encode())
    h.update(_cpu_id().encode())
    return h.hexdigest()[:20]


def _cpu_id() -> str:
    """platform.machine() and, on Linux, the CPU's feature flags (llvmlite's host-CPU query costs
    a 50 ms import of LLVM: not at every start)."""
    import platform

    ident = platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            for line in f:
                if line.startswith(("flags", "Features", "model name")):
                    ident += "|" + line.strip()
                if line.strip() == "":
                    break   # (the first CPU's block is enough)
    except OSError:
        ident += "|" + platform.processor()
    return ident


def _numba_version() -> str:
    """numba's installed version, from the name of its ``.dist-info`` folder (importlib.metadata
    costs 10 ms to import), with the package file's size and time as a fallback."""
    spec = importlib.util.find_spec("numba")
    if spec is None or not spec.origin:
        return "none"
    pkg = Path(spec.origin).parent
    names = sorted(p.name for p in pkg.parent.glob("numba-*.dist-info"))
    if names:
        return names[-1]
    st = (pkg / "_version.py").stat() if (pkg / "_version.py").is_file() else Path(spec.origin).stat()
    return f"{st.st_size}-{st.st_mtime_ns}"


def cache_dir() -> Path:
    """Where the module is built and looked for: ``$FLEXPIN_AOT_DIR`` if set (e.g. for a
    read-only install), else beside numba's cache of the kernels (``flexpin/__pycache__``)."""
    d = os.environ.get("FLEXPIN_AOT_DIR", "").strip()
    return Path(d).expanduser() if d else PACKAGE_DIR / "__pycache__"


def module_path(key: str | None = None, folder: Path | None = None) -> Path:
    """The extension file of the ahead-of-time module for ``key`` (default: this build's)."""
    key = key or module_key()
    return Path(folder or cache_dir()) / f"{PREFIX}{key}{importlib.machinery.EXTENSION_SUFFIXES[0]}"


def enabled() -> bool:
    return os.environ.get("FLEXPIN_AOT", "1").strip().lower() not in ("0", "no", "off", "false")


# ============================================================================ loading
class _State:
    loaded = False
    module = None          # the extension module, or None
    manifest: dict = {}    # (kernel module, function) -> {args_key: export name}
    recording: dict | None = None   # during build(): (kernel module, function) -> {args_key: numba types}
    folder: Path | None = None      # load from here instead of cache_dir() (tests)


def _load() -> None:
    if _State.loaded:
        return
    _State.loaded = True
    if not enabled():
        return
    try:
        path = module_path(folder=_State.folder)
        man = path.with_suffix("").with_suffix(".manifest")
        if not (path.is_file() and man.is_file()):
            return
        manifest = pickle.loads(man.read_bytes())
        name = path.name.split(".", 1)[0]
        spec = importlib.util.spec_from_file_location(name, path)
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
    except Exception as exc:   # noqa: BLE001  (a damaged file: the just-in-time kernels do the work)
        warnings.warn(f"flexpin: ignoring the ahead-of-time kernels ({exc}); run `flexpin compile` to rebuild",
                      stacklevel=3)
        return
    _State.module, _State.manifest = mod, manifest


def loaded_module():
    """The ahead-of-time extension module in use, or None."""
    _load()
    return _State.module


def reset(folder: Path | None = None) -> None:
    """Forget the loaded module (the next call loads again, from ``folder`` if given)."""
    _State.loaded, _State.module, _State.manifest, _State.folder = False, None, {}, folder
    _forget_entries()


# ============================================================================ call sites
class _Entry:
    """One kernel entry point: the ahead-of-time function for recorded argument types, numba's
    dispatcher for any other."""

    __slots__ = ("_km", "_name", "_variants")

    def __init__(self, km: "KernelModule", name: str, variants: dict):
        self._km, self._name, self._variants = km, name, variants

    def __call__(self, *args):
        rec = _State.recording
        if rec is not None:
            from numba import typeof

            rec.setdefault((self._km._name, self._name), {})[args_key(args)] = tuple(typeof(a) for a in args)
        else:
            f = self._variants.get(args_key(args))
            if f is not None:
                return f(*args)
        return getattr(self._km._jit(), self._name)(*args)

    @property
    def jit(self):
        """numba's dispatcher of this entry point."""
        return getattr(self._km._jit(), self._name)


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


def build(folder: Path | None = None, *, log: Callable[[str], None] | None = None) -> Path:
    """Compile the ahead-of-time module (see the module docstring) into ``folder`` (default:
    beside numba's cache) and remove older ones there.

    Returns
    -------
    Path
        The extension file written.

    Raises
    ------
    RuntimeError
        When numba's ``pycc`` cannot compile (no C compiler, no Python headers): the
        just-in-time kernels keep working.
    """
    log = log or (lambda s: None)
    folder = Path(folder or cache_dir())
    folder.mkdir(parents=True, exist_ok=True)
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

    import llvmlite.binding as llb

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            from numba.pycc import CC
        except ImportError as exc:
            raise RuntimeError(f"flexpin: numba {_numba_version()} has no ahead-of-time compiler (numba.pycc: "
                               f"{exc}); the just-in-time kernels keep working") from exc

        name = f"{PREFIX}{key}"
        cc = CC(name)
        cc.target_cpu = llb.get_host_cpu_name()
        manifest: dict = {}
        for (mod_name, fn), sigs in sorted(recorded.items()):
            disp = getattr(importlib.import_module(f"flexpin.{mod_name}"), fn)
            for i, (akey, argtypes) in enumerate(sigs.items()):
                cres = disp.overloads.get(argtypes)
                if cres is None:
                    disp.compile(argtypes)
                    cres = disp.overloads[argtypes]
                export = f"{mod_name.strip('_')}__{fn}__{i}"
                cc.export(export, cres.signature.return_type(*argtypes))(disp.py_func)
                manifest.setdefault((mod_name, fn), {})[akey] = export
        with tempfile.TemporaryDirectory(prefix="flexpin_aot_build_", dir=folder) as tmp:
            cc.output_dir = tmp
            try:
                cc.compile()
            except Exception as exc:   # noqa: BLE001
                raise RuntimeError(f"flexpin: the ahead-of-time build failed ({type(exc).__name__}: {exc}); "
                                   "the just-in-time kernels keep working") from exc
            built = Path(tmp) / Path(cc.output_file).name
            man_tmp = Path(tmp) / "manifest"
            man_tmp.write_bytes(pickle.dumps(manifest))
            os.replace(man_tmp, target.with_suffix("").with_suffix(".manifest"))
            os.replace(built, target)   # (last: the loader needs both files)
    for f in folder.glob(f"{PREFIX}*"):
        if not f.name.startswith(f"{PREFIX}{key}") and f.is_file():
            try:
                f.unlink()
            except OSError:
                pass
    log(f"compiled {sum(len(v) for v in manifest.values())} entry points ahead of time in "
        f"{time.perf_counter() - t1:.1f} s -> {target}")
    return target


def ensure_built(log: Callable[[str], None] | None = None) -> Path | None:
    """Build the module once, when missing (after a command's job: see :mod:`flexpin.cli`);
    None when disabled, already there, or the build failed (said through ``log``)."""
    if not enabled() or module_path().is_file():
        return None
    lock = cache_dir() / f"{PREFIX}building.lock"
    try:
        cache_dir().mkdir(exist_ok=True)
        fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    except FileExistsError:
        if time.time() - lock.stat().st_mtime < 900:
            return None   # another process is building it
        lock.unlink(missing_ok=True)
        return ensure_built(log)
    except OSError:
        return None   # read-only install
    os.close(fd)
    try:
        return build(log=log)
    except RuntimeError as exc:
        (log or print)(str(exc))
        return None
    finally:
        lock.unlink(missing_ok=True)


def remove_built(folder: Path | None = None) -> None:
    """Delete every ahead-of-time module in ``folder`` (default: beside numba's cache)."""
    for f in Path(folder or cache_dir()).glob(f"{PREFIX}*"):
        if f.is_dir():
            shutil.rmtree(f, ignore_errors=True)
        else:
            f.unlink(missing_ok=True)
