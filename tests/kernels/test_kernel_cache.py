"""numba's cache is cleared when any kernel module's source changes (flexpin._kernels._cache)."""

from pathlib import Path

from flexpin._kernels import _cache as jc


def _package(tmp_path: Path) -> Path:
    pkg = tmp_path / "pkg"
    (pkg / "__pycache__").mkdir(parents=True)
    for m in jc.KERNEL_MODULES:
        (pkg / f"{m}.py").write_text(f"# {m}\n")
    return pkg


def _cache_files(pkg: Path):
    c = pkg / "__pycache__"
    files = [
        c / "plant.chain_state_terms-93.py311.nbi",
        c / "plant.chain_state_terms-93.py311.1.nbc",
        c / "rosenbrock.advance-405.py311.nbi",
    ]
    for f in files:
        f.write_text("x")
    other = c / "arm.cpython-311.pyc"  # not numba's: never touched
    other.write_text("x")
    return files, other


def test_edit_of_one_kernel_module_clears_every_kernel_cache(tmp_path):
    pkg = _package(tmp_path)
    files, other = _cache_files(pkg)
    assert jc.ensure_fresh(pkg)  # no stamp yet: cleared, stamp written
    assert not any(f.exists() for f in files) and other.exists()
    assert (pkg / "__pycache__" / jc.STAMP).read_text() == jc.sources_digest(pkg)
    files, _ = _cache_files(pkg)
    jc._checked.discard(pkg)
    assert not jc.ensure_fresh(pkg)  # unchanged sources: cache kept
    assert all(f.exists() for f in files)
    (pkg / "chain.py").write_text("# edited\n")  # a callee changed in another module
    jc._checked.discard(pkg)
    assert jc.ensure_fresh(pkg)
    assert not any(f.exists() for f in files)


def test_checked_once_per_process(tmp_path):
    pkg = _package(tmp_path)
    jc.ensure_fresh(pkg)  # first check of this process
    files, _ = _cache_files(pkg)
    (pkg / "plant.py").write_text("# edited\n")
    assert not jc.ensure_fresh(pkg)  # the same process: files it may have loaded stay
    assert all(f.exists() for f in files)


def test_edit_of_the_layouts_clears_the_cache_too(tmp_path):
    """layouts.EULER_SINGULAR_COS is compiled into the kernels as a constant."""
    pkg = _package(tmp_path)
    (pkg / "layouts.py").write_text("EULER_SINGULAR_COS = 1e-6\n")
    jc.ensure_fresh(pkg)
    files, _ = _cache_files(pkg)
    (pkg / "layouts.py").write_text("EULER_SINGULAR_COS = 1e-3\n")
    jc._checked.discard(pkg)
    assert jc.ensure_fresh(pkg)
    assert not any(f.exists() for f in files)


def test_a_numba_cache_dir_of_the_environment_is_kept_fresh_too(tmp_path, monkeypatch):
    """With NUMBA_CACHE_DIR set, numba caches the kernels under it, in the folder its own locator
    names; an edit of a kernel module clears that folder too (and flexpin compile --force)."""
    from numba.core.caching import _CacheLocator

    pkg = _package(tmp_path)
    root = tmp_path / "numba-cache"
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(root))
    numba_dir = root / _CacheLocator.get_suitable_cache_subpath(str(pkg / "chain.py"))
    assert jc.cache_dirs(pkg) == [pkg / "__pycache__", numba_dir]
    jc.ensure_fresh(pkg)  # stamps both folders
    assert (numba_dir / jc.STAMP).read_text() == jc.sources_digest(pkg)
    stale = [numba_dir / "closed_loop.closed_loop_f-350.py311.nbi", numba_dir / "chain.mass_matrix-339.py311.1.nbc"]
    for f in stale:
        f.write_text("x")
    (pkg / "chain.py").write_text("# edited\n")
    jc._checked.discard(pkg)
    assert jc.ensure_fresh(pkg)
    assert not any(f.exists() for f in stale)
    for f in stale:
        f.write_text("x")
    assert jc.clear_cache(pkg) == 2
