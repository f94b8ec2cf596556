"""Keep numba's on-disk cache of flexpin's kernels consistent with their sources.

numba's ``cache=True`` checks only the file that defines a function: a kernel that calls a
function from another module keeps its compiled copy of the old callee after that module changes
(measured here: after an edit of the chain kernel, the closed-loop kernels went on using the
previous mass matrix).  flexpin's kernels call across the modules of this package, so
:func:`ensure_fresh` hashes their sources and clears the cached kernels when the hash differs from
the one stored beside them.  The package's ``__init__`` calls it, before any kernel module is
imported and numba loads anything from the cache.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numpy as np

#: the modules whose numba functions call one another (all of this package's kernel modules)
KERNEL_MODULES = (
    "calls",
    "chain",
    "closed_loop",
    "frames",
    "layouts",
    "mu_tip",
    "plant",
    "rigid",
    "rosenbrock",
    "tip_algebra",
)
STAMP = "flexpin_kernels.sha256"
_checked: set = set()


#: the sources hashed (the kernel modules; layouts holds EULER_SINGULAR_COS, compiled in as a constant)
DIGESTED_MODULES = KERNEL_MODULES


def sources_digest(package_dir: Path) -> str:
    """SHA-256 of the kernel modules' sources (:data:`DIGESTED_MODULES`) and of numpy's version.

    numba's own cache check covers numba's version but not numpy's, so a cache written where
    another numpy was installed (pip's build environment, for one) is cleared, not loaded.
    """
    h = hashlib.sha256()
    h.update(f"numpy {np.__version__}\n".encode())
    for m in DIGESTED_MODULES:
        f = package_dir / f"{m}.py"
        h.update(m.encode())
        h.update(f.read_bytes() if f.is_file() else b"")
    return h.hexdigest()


def cache_dirs(package_dir: Path | None = None) -> list[Path]:
    """The folders where numba caches this package's kernels: ``__pycache__`` beside the sources,
    and, when the environment sets ``NUMBA_CACHE_DIR``, numba's folder for them under it
    (``<folder name>_<SHA-1 of its absolute path>``, numba's ``get_suitable_cache_subpath``).

    Parameters
    ----------
    package_dir : Path, optional
        The kernel package's folder (default: this one).

    Returns
    -------
    list of Path
    """
    package_dir = Path(package_dir or Path(__file__).parent)
    dirs = [package_dir / "__pycache__"]
    root = os.environ.get("NUMBA_CACHE_DIR")
    if root:
        src = os.path.abspath(package_dir)
        dirs.append(Path(root) / f"{os.path.basename(src)}_{hashlib.sha1(src.encode()).hexdigest()}")
    return dirs


def ensure_fresh(package_dir: Path | None = None) -> bool:
    """Clear flexpin's numba cache files when the kernel sources changed since they were written.

    Parameters
    ----------
    package_dir : Path, optional
        The kernel package's folder (default: this one); numba caches its kernels in the folders
        of :func:`cache_dirs`, each of which keeps its own stamp of the sources.

    Returns
    -------
    bool
        True when stale cache files were removed.
    """
    package_dir = Path(package_dir or Path(__file__).parent)
    if package_dir in _checked:
        return False
    _checked.add(package_dir)
    digest = sources_digest(package_dir)
    removed = False
    for cache in cache_dirs(package_dir):
        removed |= _ensure_fresh_dir(cache, digest)
    return removed


def _ensure_fresh_dir(cache: Path, digest: str) -> bool:
    stamp = cache / STAMP
    try:
        if stamp.read_text().strip() == digest:
            return False
    except OSError:
        pass
    removed = _clear_dir(cache) > 0
    try:
        cache.mkdir(parents=True, exist_ok=True)
        tmp = cache / f"{STAMP}.{os.getpid()}"
        tmp.write_text(digest)
        os.replace(tmp, stamp)
    except OSError:  # read-only install: numba then caches elsewhere or not at all
        pass
    return removed


def clear_cache(package_dir: Path | None = None) -> int:
    """Remove numba's cached kernels of this package (``flexpin compile --force``), in every
    folder of :func:`cache_dirs`.

    Parameters
    ----------
    package_dir : Path, optional
        The kernel package's folder (default: this one).

    Returns
    -------
    int
        How many cache files were removed.
    """
    return sum(_clear_dir(cache) for cache in cache_dirs(package_dir))


def _clear_dir(cache: Path) -> int:
    removed = 0
    if cache.is_dir():
        for f in cache.iterdir():
            if f.suffix in (".nbi", ".nbc") and f.name.split(".", 1)[0] in KERNEL_MODULES:
                try:
                    f.unlink()
                    removed += 1
                except OSError:  # another process removed it, or a read-only install
                    pass
    return removed
