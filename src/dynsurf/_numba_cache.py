"""Point numba's on-disk cache at a directory keyed by a hash of dynsurf's sources.

numba invalidates a cached function only when *its own* file changes, not when a compiled
function it calls (in another file) changes, so an edited block could silently keep running
its old machine code inside a cached kernel.  Keying the cache directory by the hash of every
source file of the package makes any edit start a fresh cache.  A ``NUMBA_CACHE_DIR`` set by
the user is respected.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import time
from pathlib import Path

#: Caches of other source versions untouched for this long are removed.
STALE_AFTER_S = 3 * 24 * 3600.0

_PKG = Path(__file__).resolve().parent


def source_hash() -> str:
    """Short SHA-256 of the package's ``.py`` files (paths and contents)."""
    h = hashlib.sha256()
    for path in sorted(_PKG.rglob("*.py")):
        h.update(str(path.relative_to(_PKG)).encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


def configure() -> str | None:
    """Set ``numba.config.CACHE_DIR`` unless the user chose one; return the directory used."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return os.environ["NUMBA_CACHE_DIR"]
    import numba

    base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "dynsurf" / "numba"
    target = base / source_hash()
    try:
        target.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None  # unwritable home: numba falls back to its default locations
    numba.config.CACHE_DIR = str(target)
    _prune(base, target)
    return str(target)


def _prune(base: Path, keep: Path) -> None:
    now = time.time()
    for d in base.iterdir():
        try:
            if d != keep and d.is_dir() and now - d.stat().st_mtime > STALE_AFTER_S:
                shutil.rmtree(d, ignore_errors=True)
        except OSError:
            pass
