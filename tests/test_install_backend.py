"""The build backend that compiles the kernels at an editable install (install/compile_backend.py).

The compilation itself is what ``.ci/run``'s ``pip install -e`` runs in a fresh clone; these tests
check the parts it rests on: the extra build requirements, the version pins, the switch, and that
the editable wheel's path hook makes ``flexpin`` (and its package data mapped from other folders)
resolve to the checkout's own files, whose paths numba's cache is keyed on.
"""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _backend():
    spec = importlib.util.spec_from_file_location("compile_backend", ROOT / "install" / "compile_backend.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_pyproject_names_the_backend():
    if sys.version_info >= (3, 11):
        import tomllib
    else:
        import tomli as tomllib
    build = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["build-system"]
    assert build["build-backend"] == "compile_backend" and build["backend-path"] == ["install"]
    assert (ROOT / "install" / "compile_backend.py").is_file()
    assert any(r.startswith("setuptools") for r in build["requires"])


def test_build_requirements_pin_the_cache_relevant_versions():
    b = _backend()
    deps = b._runtime_dependencies()
    names = sorted(d.split(">")[0].split(";")[0].strip() for d in deps)
    assert names == ["numba", "numpy", "pin", "scipy", "tomli"]  # (the compilation imports no others)
    req = b.build_requirements(deps, {"numba": "0.61.0", "numpy": "2.1.0", "llvmlite": "0.44.0", "scipy": "1.14.0"})
    assert req[: len(deps)] == deps
    assert req[len(deps) :] == ["numba==0.61.0", "numpy==2.1.0", "llvmlite==0.44.0"]  # (scipy keys no cache)
    assert b.build_requirements(deps, {}) == deps


def test_no_pin_the_project_rejects():
    """An installed version outside the project's bound is not pinned (pip replaces it in the
    target environment too; pinning it would make the build's requirements unsatisfiable)."""
    b = _backend()
    deps = ["numba>=0.59", "numpy>=1.24"]
    assert b.build_requirements(deps, {"numba": "0.58.1", "numpy": "1.23.5"}) == deps
    assert b.build_requirements(deps, {"numba": "0.60.0", "numpy": "1.23.5"}) == deps + ["numba==0.60.0"]


@pytest.mark.parametrize("value, enabled", [(None, True), ("1", True), ("0", False), ("off", False), ("No", False)])
def test_switch(monkeypatch, value, enabled):
    b = _backend()
    if value is None:
        monkeypatch.delenv(b.SWITCH, raising=False)
    else:
        monkeypatch.setenv(b.SWITCH, value)
    assert b.compile_enabled() is enabled


def test_switch_off_adds_no_requirements(monkeypatch):
    b = _backend()
    monkeypatch.setenv(b.SWITCH, "0")
    from setuptools import build_meta

    assert b.get_requires_for_build_editable() == build_meta.get_requires_for_build_editable()
    monkeypatch.setenv(b.SWITCH, "1")
    monkeypatch.setattr(b, "_target_versions", lambda: {"numba": "9.9"})
    extra = b.get_requires_for_build_editable()[len(build_meta.get_requires_for_build_editable()) :]
    assert extra == b._runtime_dependencies() + ["numba==9.9"]


def test_target_versions_are_this_environments():
    import numba
    import numpy

    v = _backend()._target_versions()
    assert v["numba"] == numba.__version__ and v["numpy"] == numpy.__version__


@pytest.mark.filterwarnings("ignore:Editable installation")  # (setuptools' note on every editable build)
def test_editable_wheel_resolves_to_the_checkout(tmp_path, monkeypatch):
    """The site folder compile_kernels builds from the editable wheel: with nothing else on the
    path (``python -I -S``), flexpin and its package data mapped from urdf/ and scenarios/ resolve
    to the project's own folders (a copy of the checkout here, so the installed flexpin cannot
    answer instead)."""
    import shutil
    import zipfile

    proj = tmp_path / "proj"
    skip = shutil.ignore_patterns("__pycache__", "*.egg-info")
    for d in ("flexpin", "urdf", "scenarios", "install"):
        shutil.copytree(ROOT / d, proj / d, ignore=skip)
    for f in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / f, proj / f)
    monkeypatch.setenv("FLEXPIN_COMPILE_AT_INSTALL", "0")
    monkeypatch.chdir(proj)  # (setuptools builds the project in the working folder)
    spec = importlib.util.spec_from_file_location("compile_backend_copy", proj / "install" / "compile_backend.py")
    b = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(b)
    name = b.build_editable(str(tmp_path / "wheel"))
    site_dir = tmp_path / "site"
    with zipfile.ZipFile(tmp_path / "wheel" / name) as z:
        z.extractall(site_dir)
    code = (
        "import importlib.machinery as im, site, sys\n"
        "site.addsitedir(sys.argv[1])\n"
        "def where(name, parent):\n"
        "    for f in sys.meta_path:\n"
        "        s = f.find_spec(name, parent) if hasattr(f, 'find_spec') else None\n"
        "        if s is not None:\n"
        "            return s.submodule_search_locations[0]\n"
        "top = where('flexpin', None)\n"
        "print(top)\n"
        "print(where('flexpin.model.urdf', [top + '/model']))\n"
        "print(where('flexpin.scenario.packaged', [top + '/scenario']))\n"
    )
    out = subprocess.run(
        [sys.executable, "-I", "-S", "-c", code, str(site_dir)],
        capture_output=True,
        text=True,
        cwd=site_dir,  # (where compile_kernels runs its bootstrap)
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    top, urdf, scenarios = (Path(p) for p in out.stdout.split())
    assert top == proj / "flexpin"
    assert urdf == proj / "urdf" and (urdf / "srms.urdf").is_file()
    assert scenarios == proj / "scenarios"


def _fake_root(tmp_path):
    """A folder with a copy of the kernel sources (so its digest is this checkout's) and a wheel."""
    import shutil
    import zipfile

    root = tmp_path / "root"
    shutil.copytree(
        ROOT / "flexpin" / "_kernels", root / "flexpin" / "_kernels", ignore=shutil.ignore_patterns("__pycache__")
    )
    wheel = tmp_path / "fake.whl"
    with zipfile.ZipFile(wheel, "w") as z:
        z.writestr("fake.pth", "")
    return root, wheel


def _digest():
    from flexpin._kernels._cache import sources_digest

    return sources_digest(ROOT / "flexpin" / "_kernels")


def test_compile_kernels_reports_and_marks_success(tmp_path, monkeypatch, capsys):
    import json

    b = _backend()
    root, wheel = _fake_root(tmp_path)
    monkeypatch.setattr(b, "_BOOTSTRAP", "import os, sys\nassert os.getcwd() == sys.argv[1]\nprint('halves 1 s, 2 s')")
    assert b.compile_kernels(wheel, root) is True
    assert "kernels compiled in" in capsys.readouterr().err
    m = json.loads((root / b.MARKER).read_text())
    assert m["ok"] is True and m["log"] == ["halves 1 s, 2 s"] and m["digest"] == _digest()


def test_compile_kernels_failure_only_warns(tmp_path, monkeypatch, capsys):
    import json

    b = _backend()
    root, wheel = _fake_root(tmp_path)
    monkeypatch.setattr(b, "_BOOTSTRAP", "raise ImportError('no module named numba')")
    assert b.compile_kernels(wheel, root) is False
    err = capsys.readouterr().err
    assert "WARNING" in err and "no module named numba" in err and "flexpin compile" in err
    m = json.loads((root / b.MARKER).read_text())
    assert m["ok"] is False and any("no module named numba" in line for line in m["log"])


def test_a_timeout_kills_the_workers_too(tmp_path):
    """The compilation's worker processes die with it (a new process group, killed whole)."""
    import os
    import time

    b = _backend()
    code = (
        "import subprocess, sys, time\n"
        "p = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(120)'])\n"
        "print(p.pid, flush=True)\n"
        "time.sleep(120)\n"
    )
    t0 = time.perf_counter()
    ok, log = b._run([sys.executable, "-c", code], str(tmp_path), timeout=3.0)
    assert not ok and "killed after 3 s" in log and time.perf_counter() - t0 < 60
    worker = int(log.split()[0])
    for _ in range(100):  # (reparented and reaped, or at least dead)
        try:
            with open(f"/proc/{worker}/stat") as f:
                if f.read().split(")")[1].split()[0] == "Z":
                    break
        except FileNotFoundError:
            break
        time.sleep(0.05)
    else:
        os.kill(worker, 9)
        pytest.fail(f"worker {worker} outlived the timeout")


def test_the_compilation_imports_only_its_build_requirements():
    """What warmup.compile_kernels imports is installed in pip's build environment: the
    distributions of the modules it loads are the build requirements' (and theirs)."""
    import importlib.metadata as md
    import os

    from packaging.markers import default_environment
    from packaging.requirements import Requirement

    code = (
        "import os, sys\n"
        "before = set(sys.modules)\n"
        "import flexpin.experiment.warmup, flexpin.sim.precompile, flexpin._kernels.warm\n"
        "for m in sorted({m.split('.')[0] for m in set(sys.modules) - before}):\n"
        "    f = getattr(sys.modules[m], '__file__', None)\n"
        "    print(m, os.path.realpath(f) if f else '-')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert out.returncode == 0, out.stderr
    loaded = dict(line.split(" ", 1) for line in out.stdout.splitlines())
    files = {}  # module file -> the distribution that installed it (cmeel's packages are not top-level)
    tails = {"/".join(f.split(os.sep)[-2:]) for f in loaded.values()}
    for d in md.distributions():
        for f in d.files or []:
            if "/".join(f.parts[-2:]) in tails:
                files[os.path.realpath(d.locate_file(f))] = d.metadata["Name"].lower()
    dists = set()
    for m, f in loaded.items():
        if m in sys.stdlib_module_names or m == "flexpin" or f == "-":
            continue
        if f not in files:  # (a module of no distribution: the interpreter's or an extension's own)
            assert "site-packages" not in f, (m, f)
            continue
        dists.add(files[f])
    # numba's optional `import yaml` (a .numba_config.yaml), present here, absent from the build
    dists -= {"pyyaml"}

    env = default_environment()
    allowed, todo = set(), [Requirement(d).name for d in _backend()._runtime_dependencies()]
    while todo:  # the requirements' closure, as pip would install it
        name = todo.pop().lower()
        if name in allowed:
            continue
        allowed.add(name)
        try:
            reqs = md.requires(name) or []
        except md.PackageNotFoundError:
            continue
        for r in map(Requirement, reqs):
            if r.marker is None or r.marker.evaluate(dict(env, extra="")):
                todo.append(r.name)
    assert {"numba", "numpy", "pin"} <= dists  # (the test sees the imports it is about)
    norm = {d.replace("_", "-") for d in dists}
    assert norm <= {a.replace("_", "-") for a in allowed}, (sorted(norm), sorted(allowed))


def test_the_install_compiled_the_kernels():
    """When this checkout was installed with the compilation on, it succeeded (pip hides a build's
    warning; a failure would only show as a slow first command).  Skipped when there is no marker
    (FLEXPIN_COMPILE_AT_INSTALL=0, a non-editable install) or the kernels changed since."""
    import json

    marker = ROOT / _backend().MARKER
    if not marker.is_file():
        pytest.skip("no install-time compilation recorded for this checkout")
    m = json.loads(marker.read_text())
    if m.get("digest") != _digest():
        pytest.skip("the kernel sources (or numpy) changed since the install")
    assert m["ok"], "the install-time compilation failed:\n" + "\n".join(m["log"])
