"""Where numba's disk cache of the kernels goes: one folder per version of their sources.

Why this module exists: numba checks only the file a cached function is defined in. A
kernel that takes a constant or inlines a function from another module ran the old one
from the cache after that module was edited (a guard edit in gcs.control._kernel once left
gcs sim on the old guard). numba offers one supported knob, the cache folder
(NUMBA_CACHE_DIR, read as numba.config.CACHE_DIR when a cached function is defined). So
each kernel is cached in a folder named by a hash over every source file it is made of: an
edit to any of them is a new folder and a fresh compile, never a stale hit, and the
kernel's other versions' folders are removed.

The setting is process-wide: a numba function with cache=True defined elsewhere after a
kernel module is cached in that kernel's folder (there is none in this project). A
NUMBA_CACHE_DIR the user set is kept, as the parent of the versioned folders.
"""

from __future__ import annotations

import hashlib
import os
import shutil
from pathlib import Path

# every file each compiled kernel is made of, relative to the folder that holds gcs/ and
# px4wire/: the kernel module and every module it imports constants or functions from, a
# kernel it calls included (tests/test_sim.py checks the lists against the kernels' imports)
_CONTROL = ("gcs/control/_kernel.py", "gcs/control/avoid.py", "gcs/control/coordinate.py", "gcs/control/pathfollow.py",
            "gcs/control/step.py", "gcs/control/track.py", "gcs/mission/geometry.py", "gcs/planning/formation.py")
KERNELS = {"planning": ("gcs/planning/_kernel.py",),
           "control": _CONTROL,
           "sim": (*_CONTROL, "gcs/sim/_kernel.py", "px4wire/physics.py")}
SRC_ROOT = Path(__file__).resolve().parents[1]


def stamp(kernel: str, texts: list[bytes]) -> str:
    """The versioned folder's name for one kernel's source texts (in KERNELS' order)."""
    h = hashlib.sha256()
    for t in texts:
        h.update(len(t).to_bytes(8, "little") + t)
    return f"{kernel}-{h.hexdigest()[:20]}"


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


def versioned_folder(root: Path, kernel: str, src_root: Path = SRC_ROOT) -> Path:
    """root / the stamp of the kernel's sources (KERNELS) under src_root as they are now."""
    return root / stamp(kernel, [(src_root / f).read_bytes() for f in KERNELS[kernel]])


def prune(root: Path, kernel: str, keep: Path) -> list[Path]:
    """Remove the kernel's other versioned folders in root (best effort: one in use
    elsewhere may stay); the ones removed."""
    gone = []
    for old in root.glob(f"{kernel}-*"):
        if old != keep and old.is_dir():
            shutil.rmtree(old, ignore_errors=True)
            gone.append(old)
    return gone


_chosen: dict[str, Path] = {}


def use_versioned_cache(kernel: str) -> Path:
    """Point numba's cache at this version of the kernel's folder. Each kernel module calls
    it after its imports, before its first @njit: numba reads the folder as each function is
    defined, so each kernel keeps its own (an edit to the control law does not recompile the
    planner's)."""
    if kernel not in _chosen:
        root = cache_root()
        _chosen[kernel] = versioned_folder(root, kernel)
        try:
            _chosen[kernel].mkdir(parents=True, exist_ok=True)
            prune(root, kernel, _chosen[kernel])
        except OSError:                 # unwritable: numba skips the folder for its own default places
            pass
    from numba import config

    config.CACHE_DIR = str(_chosen[kernel])  # type: ignore[attr-defined]  # set by numba.config from the environment
    return _chosen[kernel]
