"""Where numba's disk cache of the kernels goes: one folder per version of their sources.

Why this module exists: numba checks only the file a cached function is defined in. A
kernel that takes a constant or inlines a function from another module ran the old one
from the cache after that module was edited (a guard edit in gcs.control._kernel once left
gcs sim on the old guard). numba offers one supported knob, the cache folder
(NUMBA_CACHE_DIR, read as numba.config.CACHE_DIR when a cached function is defined). So
the kernels are cached in a folder named by a hash over every source file they are made
of: an edit to any of them is a new folder and a fresh compile, never a stale hit, and the
other versions' folders are removed.

The folder is process-wide: any other numba function with cache=True defined after this
runs is cached there too (none in this project). A NUMBA_CACHE_DIR the user set is kept,
as the parent of the versioned folders.
"""

from __future__ import annotations

import hashlib
import os
import shutil
from pathlib import Path

# every file the compiled kernels are made of, relative to the folder that holds gcs/ and
# px4wire/: the kernel modules and every module they import constants or functions from
# (tests/test_sim.py checks the list against the kernels' imports)
KERNEL_SOURCES = ("gcs/control/_kernel.py", "gcs/control/avoid.py", "gcs/control/coordinate.py",
                  "gcs/control/pathfollow.py", "gcs/control/step.py", "gcs/control/track.py",
                  "gcs/mission/geometry.py", "gcs/planning/formation.py", "gcs/planning/_kernel.py",
                  "gcs/sim/_kernel.py", "px4wire/physics.py")
PREFIX = "kernels-"
SRC_ROOT = Path(__file__).resolve().parents[1]


def stamp(texts: list[bytes]) -> str:
    """The versioned folder's name for these source texts (in KERNEL_SOURCES' order)."""
    h = hashlib.sha256()
    for t in texts:
        h.update(len(t).to_bytes(8, "little") + t)
    return PREFIX + h.hexdigest()[:20]


def cache_root() -> Path:
    """The parent of the versioned folders: the user's NUMBA_CACHE_DIR if set, else
    gcs/__pycache__/numba beside the sources (numba's own default place) when it is
    writable, else the user's cache folder (an installed, read-only package)."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return Path(os.environ["NUMBA_CACHE_DIR"])
    beside = SRC_ROOT / "gcs" / "__pycache__"
    if os.access(beside if beside.exists() else beside.parent, os.W_OK):
        return beside / "numba"
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "gcs" / "numba"


def versioned_folder(root: Path, src_root: Path = SRC_ROOT) -> Path:
    """root / the stamp of KERNEL_SOURCES under src_root as they are now."""
    return root / stamp([(src_root / f).read_bytes() for f in KERNEL_SOURCES])


def prune(root: Path, keep: Path) -> list[Path]:
    """Remove root's other versioned folders (best effort: one in use elsewhere may stay);
    the ones removed."""
    gone = []
    for old in root.glob(PREFIX + "*"):
        if old != keep and old.is_dir():
            shutil.rmtree(old, ignore_errors=True)
            gone.append(old)
    return gone


_chosen: Path | None = None


def use_versioned_cache() -> Path:
    """Point numba's cache at this version's folder (once per process; later calls return
    it). Every kernel module calls it after its imports, before its first @njit."""
    global _chosen
    if _chosen is None:
        from numba import config

        root = cache_root()
        _chosen = versioned_folder(root)
        try:
            _chosen.mkdir(parents=True, exist_ok=True)
            prune(root, _chosen)
        except OSError:                 # unwritable: numba skips the folder for its own default places
            pass
        config.CACHE_DIR = str(_chosen)  # type: ignore[attr-defined]  # set by numba.config from the environment
    return _chosen
