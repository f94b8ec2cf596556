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
    req = b.build_requirements(deps, {"numba": "0.61.0", "numpy": "2.1.0", "scipy": "1.14.0"})
    assert req[: len(deps)] == deps
    assert req[len(deps) :] == ["numba==0.61.0", "numpy==2.1.0"]  # (scipy does not key the cache)
    assert b.build_requirements(deps, {}) == deps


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
        cwd=tmp_path,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    top, urdf, scenarios = (Path(p) for p in out.stdout.split())
    assert top == proj / "flexpin"
    assert urdf == proj / "urdf" and (urdf / "srms.urdf").is_file()
    assert scenarios == proj / "scenarios"
