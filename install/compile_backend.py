"""flexpin's build backend: setuptools', plus the numba kernels compiled at install time.

``pip install -e .`` (README's first command) builds an editable wheel with setuptools and then,
here, compiles flexpin's numba kernels into numba's on-disk cache beside the sources
(``flexpin/_kernels/__pycache__``), so the first ``flexpin`` command loads them instead of
compiling for about a minute.  The compilation is the one a first ``flexpin reproduce`` does
(:func:`flexpin.experiment.warmup.compile_kernels`, two processes), run in pip's build
environment on the checkout's own files: the editable wheel's path hook is added to that
environment's ``sys.path`` (:func:`site.addsitedir` of the unpacked wheel), so the kernels are
compiled from the very files the installed package imports, which is what numba's cache is
keyed on (source path, modification time and size, byte code, numba's version and the CPU).

The build environment therefore gets the runtime dependencies the compilation imports
(:data:`COMPILE_NEEDS`: numba, numpy, scipy and Pinocchio, with the project's version bounds) as
build requirements (:func:`get_requires_for_build_editable`).  When the target environment
already has numba, llvmlite or numpy (a re-install), the build environment is pinned to those
versions where the project's bounds admit them, since numba discards a cache written by another
version of itself (and flexpin's stamp one written against another numpy).

Set ``FLEXPIN_COMPILE_AT_INSTALL=0`` to skip the compilation and the extra build requirements
(an offline install whose index lacks their wheels needs it); the first command then compiles
what it needs, as ``flexpin compile`` does.  A failed compilation never fails the install: it
prints why (pip shows it with ``-v``), writes the outcome to :data:`MARKER` (which the test
suite checks), and the kernels are compiled on first use.  The compilation forks its workers; on
platforms without ``fork`` they would not see the unpacked path hook, so there it fails and the
first use compiles.  A regular (non-editable) wheel is built by setuptools alone: its installed
files are copies, whose cache numba would not find here.
"""

from __future__ import annotations

import importlib.util
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
import zipfile
from pathlib import Path

from setuptools import build_meta as _setuptools
from setuptools.build_meta import (  # noqa: F401  (the PEP 517 hooks setuptools implements as they are)
    build_sdist,
    build_wheel,
    get_requires_for_build_sdist,
    get_requires_for_build_wheel,
    prepare_metadata_for_build_editable,
    prepare_metadata_for_build_wheel,
)

ROOT = Path(__file__).resolve().parent.parent
#: the packages whose versions the cache depends on (pinned to the target environment's, if any)
PINNED = ("numba", "llvmlite", "numpy")
#: the runtime dependencies that :func:`flexpin.experiment.warmup.compile_kernels` imports
COMPILE_NEEDS = ("numba", "numpy", "scipy", "pin", "tomli")
SWITCH = "FLEXPIN_COMPILE_AT_INSTALL"
#: the longest the compilation may take (s); then it and its worker processes are killed
TIMEOUT_S = 1800.0
#: the outcome of the last install-time compilation, beside the cache (tests/test_install_backend.py
#: reads it: a failed compilation would otherwise pass unnoticed, pip hiding a build's messages)
MARKER = Path("flexpin", "_kernels", "__pycache__", "install_compile.json")


def compile_enabled() -> bool:
    """False when ``FLEXPIN_COMPILE_AT_INSTALL`` is 0, no, false or off (any case)."""
    return os.environ.get(SWITCH, "1").strip().lower() not in ("0", "no", "false", "off")


def _runtime_dependencies() -> list[str]:
    """The requirements of ``[project] dependencies`` in pyproject.toml named in :data:`COMPILE_NEEDS`."""
    text = (ROOT / "pyproject.toml").read_text(encoding="utf-8")
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # (a build requirement on 3.10)
        import tomli as tomllib
    deps = tomllib.loads(text)["project"]["dependencies"]
    return [d for d in deps if re.match(r"[A-Za-z0-9_.-]+", d).group(0).lower() in COMPILE_NEEDS]


def _target_versions() -> dict[str, str]:
    """Versions of :data:`PINNED` installed in the environment pip installs into.

    pip runs this backend with that environment's interpreter and hides its site-packages from
    the build; ``python -I`` (no PYTHONPATH, no user site) sees them again.
    """
    code = (
        "import importlib.metadata as m, json\n"
        "v = {}\n"
        f"for n in {PINNED!r}:\n"
        "    try:\n"
        "        v[n] = m.version(n)\n"
        "    except m.PackageNotFoundError:\n"
        "        pass\n"
        "print(json.dumps(v))\n"
    )
    try:
        out = subprocess.run([sys.executable, "-I", "-c", code], capture_output=True, text=True, timeout=60)
        return json.loads(out.stdout) if out.returncode == 0 else {}
    except (OSError, ValueError, subprocess.SubprocessError):
        return {}


def build_requirements(dependencies: list[str], installed: dict[str, str]) -> list[str]:
    """The compilation's runtime dependencies, with ``name==version`` added for each installed one of
    :data:`PINNED` (so the build's numba writes a cache the target's numba reads) whose version
    the project's own bound for it admits (an installed numpy the project rejects is not pinned:
    pip replaces it in the target too).

    Parameters
    ----------
    dependencies : list of str
        The project's requirement strings.
    installed : dict
        Package name -> version already in the target environment.

    Returns
    -------
    list of str
    """
    from packaging.requirements import Requirement  # (a build requirement)
    from packaging.version import InvalidVersion

    bounds = {}
    for d in dependencies:
        r = Requirement(d)
        bounds[r.name.lower()] = r.specifier
    pins = []
    for n, v in installed.items():
        if n not in PINNED:
            continue
        try:
            if v in bounds.get(n, ()) or n not in bounds:
                pins.append(f"{n}=={v}")
        except InvalidVersion:
            pass
    return list(dependencies) + pins


def get_requires_for_build_editable(config_settings=None):
    """setuptools' requirements, plus the runtime dependencies the compilation imports (pinned)."""
    base = _setuptools.get_requires_for_build_editable(config_settings)
    if not compile_enabled():
        return base
    return base + build_requirements(_runtime_dependencies(), _target_versions())


_BOOTSTRAP = """\
import site, sys
site.addsitedir(sys.argv[1])  # the editable wheel's .pth: flexpin resolves to the checkout
from flexpin.experiment.warmup import compile_kernels
plant, step = compile_kernels()
print(f"closed-loop half {plant:.1f} s, step half {step:.1f} s")
"""


def _run(args: list[str], cwd: str, timeout: float) -> tuple[bool, str]:
    """Run ``args`` in a new process group: (succeeded, its output).  On a timeout the whole group
    is killed (the compilation's worker processes and manager too, not the bootstrap alone)."""
    try:
        p = subprocess.Popen(
            args, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True
        )
    except OSError as exc:
        return False, repr(exc)
    try:
        out, _ = p.communicate(timeout=timeout)
        return p.returncode == 0, out.strip()
    except subprocess.TimeoutExpired:
        try:
            os.killpg(p.pid, signal.SIGKILL)
        except OSError:
            pass
        out, _ = p.communicate()
        return False, f"{out.strip()}\n(killed after {timeout:.0f} s)"


def _sources_digest(root: Path) -> str | None:
    """:func:`flexpin._kernels._cache.sources_digest` of the checkout at ``root`` (the module loaded
    by its path: importing flexpin here would need the whole package), or None."""
    try:
        spec = importlib.util.spec_from_file_location("_flexpin_cache", root / "flexpin" / "_kernels" / "_cache.py")
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        return mod.sources_digest(root / "flexpin" / "_kernels")
    except Exception:  # (numpy missing, say: the marker then matches no digest)
        return None


def _write_marker(root: Path, record: dict) -> None:
    path = root / MARKER
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(record, indent=1))
    except OSError:  # (a read-only checkout)
        pass


def compile_kernels(wheel: Path, root: Path = ROOT) -> bool:
    """Compile the kernels of the package of the editable ``wheel``
    (:func:`flexpin.experiment.warmup.compile_kernels`, two processes); True when it succeeded.
    The outcome is written to :data:`MARKER` with the kernel sources' digest.

    Parameters
    ----------
    wheel : Path
        The editable wheel just built (its ``.pth`` file and path finder are unpacked into a
        temporary folder that the compiling interpreter adds as a site directory).
    root : Path
        The checkout (where the marker goes).

    Returns
    -------
    bool
    """
    t0 = time.perf_counter()
    print(
        f"flexpin: compiling the numba kernels into their cache (about a minute; {SWITCH}=0 skips it) ...",
        file=sys.stderr,
        flush=True,
    )
    with tempfile.TemporaryDirectory(prefix="flexpin-editable-") as site_dir:
        with zipfile.ZipFile(wheel) as z:
            z.extractall(site_dir)
        # run in the site folder itself (it holds only the wheel's files): a folder named flexpin
        # in the working directory would otherwise shadow the path finder, which comes after it
        ok, log = _run([sys.executable, "-c", _BOOTSTRAP, site_dir], site_dir, TIMEOUT_S)
    dt = time.perf_counter() - t0
    lines = log.splitlines()
    _write_marker(root, {"ok": ok, "seconds": round(dt, 1), "digest": _sources_digest(root), "log": lines[-15:]})
    if ok:
        print(
            f"flexpin: kernels compiled in {dt:.1f} s ({lines[-1] if lines else ''})",
            file=sys.stderr,
            flush=True,
        )
    else:
        tail = "\n".join(lines[-15:])
        print(
            f"flexpin: WARNING: compiling the kernels at install failed after {dt:.1f} s; the first "
            f"command will compile them instead (or run `flexpin compile`).\n{tail}",
            file=sys.stderr,
            flush=True,
        )
    return ok


def build_editable(wheel_directory, config_settings=None, metadata_directory=None):
    """setuptools' editable wheel, then the kernels compiled into numba's cache."""
    name = _setuptools.build_editable(wheel_directory, config_settings, metadata_directory)
    if compile_enabled():
        compile_kernels(Path(wheel_directory) / name)
    return name
