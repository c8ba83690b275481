"""Where numba caches dynsurf's compiled code: a directory keyed by a hash of its sources.

Why a keyed directory
---------------------
numba invalidates a cached function only when *its own* file changes, not when a compiled
function it calls (in another file) changes, so an edited block could silently keep running
its old machine code inside a cached kernel.  Keying the cache directory by the hash of every
source file in the compiled parts of the package (:data:`COMPILED_PARTS`: core, blocks, loops,
engine, plants, metrics) makes any edit there start a fresh cache.

Where (:func:`cache_location`, resolved once per process)
---------------------------------------------------------
1. ``$NUMBA_CACHE_DIR/dynsurf/<hash>`` when the user set ``NUMBA_CACHE_DIR`` (or
   ``numba.config.CACHE_DIR``), else ``$XDG_CACHE_HOME/dynsurf/numba/<hash>`` (default
   ``~/.cache``).
2. If that is not writable (read-only HOME, read-only mount): a private per-user folder
   ``<tempfile.gettempdir()>/dynsurf-<uid>/numba/<hash>`` (mode 0700, refused unless owned by
   this user).  When the read-only directory of step 1 already holds a cache it is copied
   there once (atomically, by renaming a finished copy), so runs stay warm.
3. If nothing is writable: an existing read-only cache of step 1 is still *loaded* from, and
   nothing is saved; without one, dynsurf compiles without caching.

Steps 2 and 3 say so once, with one :class:`CacheWarning` naming the directory that could not
be used and the one used.  Nothing is ever written into the package folder, and
``numba.config.CACHE_DIR`` is left untouched: ``import dynsurf`` does not move the caches of
the user's own ``@njit(cache=True)`` functions.  :func:`cache_root` is also where
:mod:`dynsurf.plants.codegen` writes its generated plant modules (``plants/``).

numba internals used (numba >= 0.59, ``numba.core.caching``; checked at import)
-------------------------------------------------------------------------------
* A locator class (subclass of ``_CacheLocator`` with ``_SourceFileBackedLocatorMixin``, so
  numba's own source stamp is used) is put at the front of ``CacheImpl._locator_classes``
  (``_CacheImpl`` in older releases).  Its ``from_function`` answers only for source files
  inside the dynsurf package or the generated-plants folder (``None`` for every other file,
  so numba's own locators handle the user's functions unchanged) and points them into
  :func:`cache_root`.  It answers even when that directory is not writable, so numba never
  falls through to ``__pycache__`` in the package nor fails with "no locator available".
  (A user-set ``NUMBA_CACHE_LOCATOR_CLASSES`` replaces numba's list, and this locator with
  it: the user's choice then wins.)
* ``Cache.load_overload`` and ``Cache.save_overload`` are wrapped.  For caches *not* placed
  by the locator above the wrappers call numba's methods unchanged.  For dynsurf's: an
  exception while loading (a truncated ``.nbc``, an empty ``.nbi``: ``EOFError``,
  ``UnpicklingError``…) sets the function's index and data files aside as ``*.corrupt``, warns
  once per process and reports a miss, so numba recompiles and saves a fresh entry; a failed
  save warns once and the run goes on; with no writable directory, saves are skipped.
  The entry's files are found through ``Cache._cache_file._index_path``,
  ``Cache._cache_path`` and ``Cache._impl.filename_base``.

If numba is older than 0.59 or any of these names is missing, dynsurf falls back to its old
behaviour (setting ``numba.config.CACHE_DIR`` to the writable keyed directory) with one
warning; :func:`configure` never raises.
"""

from __future__ import annotations

import functools
import glob
import hashlib
import os
import shutil
import stat
import tempfile
import threading
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

#: Caches of other source versions untouched for this long are removed.
STALE_AFTER_S = 3 * 24 * 3600.0

#: Sub-folder of :func:`cache_root` holding the generated plant modules.
GENERATED_SUBDIR = "plants"

#: Sub-folder of :func:`cache_root` holding numba's cache of the generated plant modules (a
#: fixed name, not a hash of the folder's path, so a copied cache stays valid).
GENERATED_NUMBA_SUBDIR = "plants_numba"

#: Oldest numba release whose caching internals the hooks were written against.
MIN_NUMBA = (0, 59)

_PKG = Path(__file__).resolve().parent
_LOCK = threading.RLock()
_LOCATION: CacheLocation | None = None
_HOOKED = False
_WARNED: set[str] = set()


class CacheWarning(UserWarning):
    """dynsurf could not use its preferred numba cache directory, or found a bad entry."""


@dataclass(frozen=True)
class CacheLocation:
    """The resolved cache directory of dynsurf's compiled code.

    Attributes
    ----------
    root : Path or None
        Directory of dynsurf's numba cache and generated plants; ``None`` when there is none
        (compiled code is then not cached).
    writable : bool
        Whether new entries can be saved under ``root``.
    preferred : Path
        The directory dynsurf would use if it were writable.
    note : str
        Why ``root`` is not ``preferred`` (empty when it is).
    """

    root: Path | None
    writable: bool
    preferred: Path
    note: str = ""


#: Parts of the package whose code numba compiles (or whose constants compiled code
#: freezes): the cache key hashes these only, so an edit to the CLI, the reports, the
#: sweeps or the scenario loader does not recompile the kernels.
COMPILED_PARTS = ("core", "blocks", "loops", "engine", "plants", "metrics.py",
                  "_numba_cache.py")


def _hash_files(paths: list[Path]) -> str:
    h = hashlib.sha256()
    for path in sorted(paths):
        h.update(str(path.relative_to(_PKG)).encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


def source_hash() -> str:
    """Short SHA-256 of the package's ``.py`` files (paths and contents): the code identity."""
    return _hash_files(list(_PKG.rglob("*.py")))


def compiled_source_hash() -> str:
    """Short SHA-256 of the :data:`COMPILED_PARTS` ``.py`` files: the cache directory's key."""
    files: list[Path] = []
    for part in COMPILED_PARTS:
        p = _PKG / part
        files.extend(p.rglob("*.py") if p.is_dir() else [p])
    return _hash_files(files)


def _warn_once(tag: str, message: str) -> None:
    with _LOCK:
        if tag in _WARNED:
            return
        _WARNED.add(tag)
    warnings.warn(" ".join(message.split()), CacheWarning, stacklevel=3)


def _preferred_base() -> Path:
    """``$NUMBA_CACHE_DIR/dynsurf``, else ``$XDG_CACHE_HOME/dynsurf/numba`` (``~/.cache``)."""
    user = os.environ.get("NUMBA_CACHE_DIR", "")
    try:
        import numba

        user = getattr(numba.config, "CACHE_DIR", "") or user
    except Exception:  # numba is a dependency; this is only belt and braces
        pass
    if user:
        return Path(user) / "dynsurf"
    xdg = os.environ.get("XDG_CACHE_HOME", "")
    if not xdg:
        try:
            xdg = str(Path.home() / ".cache")
        except (RuntimeError, KeyError):  # no HOME and no passwd entry
            xdg = os.path.join(os.getcwd(), ".cache")
    return Path(xdg) / "dynsurf" / "numba"


def _writable(d: Path) -> bool:
    """Create ``d`` if needed and check that a file can be written in it."""
    try:
        d.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=d).close()
        return True
    except OSError:
        return False


def _private_base() -> Path | None:
    """``<tmp>/dynsurf-<uid>``, created 0700 and owned by this user, else ``None``."""
    try:
        uid = os.getuid() if hasattr(os, "getuid") else None
        name = f"dynsurf-{uid}" if uid is not None else f"dynsurf-{os.getlogin()}"
        d = Path(tempfile.gettempdir()) / name
        try:
            d.mkdir(mode=0o700)
        except FileExistsError:
            pass
        st = d.lstat()
        if not stat.S_ISDIR(st.st_mode):
            return None
        if uid is not None and (st.st_uid != uid or st.st_mode & 0o022):
            return None  # someone else's folder: never load pickles from it
        return d
    except (OSError, RuntimeError):  # gettempdir raises when no temporary dir is usable
        return None


def _has_entries(d: Path) -> bool:
    try:
        return d.is_dir() and any(d.rglob("*.nbi"))
    except OSError:
        return False


def _seed(src: Path, dst: Path) -> bool:
    """Copy the read-only cache ``src`` to the (absent) ``dst`` once; True if ``dst`` is new."""
    tmp = dst.with_name(f"{dst.name}.seed-{os.getpid()}-{threading.get_ident()}")
    try:
        for dirpath, dirnames, filenames in os.walk(src):
            rel = Path(dirpath).relative_to(src)
            (tmp / rel).mkdir(mode=0o700, parents=True, exist_ok=True)
            dirnames[:] = [n for n in dirnames if not n.endswith(".corrupt")]
            for name in filenames:
                if ".tmp." in name or name.endswith((".corrupt", ".tmp")):
                    continue  # a write in progress, or a set-aside entry
                target = tmp / rel / name
                shutil.copy2(Path(dirpath) / name, target)
                os.chmod(target, stat.S_IRUSR | stat.S_IWUSR)
        os.rename(tmp, dst)  # atomic: another process seeding at once loses the race cleanly
        return True
    except OSError:
        shutil.rmtree(tmp, ignore_errors=True)
        return False


def _resolve() -> CacheLocation:
    base = _preferred_base()
    preferred = base / compiled_source_hash()
    if _writable(preferred):
        _touch_and_prune(base, preferred)
        return CacheLocation(preferred, True, preferred)
    existing = _has_entries(preferred)
    private = _private_base()
    if private is not None:
        fb_base = private / "numba"
        fallback = fb_base / preferred.name
        seeded = False
        if existing and not fallback.exists():
            try:
                fb_base.mkdir(mode=0o700, exist_ok=True)
                seeded = _seed(preferred, fallback)
            except OSError:
                pass
        if _writable(fallback):
            _touch_and_prune(fb_base, fallback)
            how = "; copied the read-only cache there" if seeded else ""
            return CacheLocation(fallback, True, preferred,
                                 f"cannot write the numba cache directory {preferred}; "
                                 f"using {fallback}{how}")
    if existing:
        return CacheLocation(preferred, False, preferred,
                             f"cannot write the numba cache directory {preferred} nor a "
                             "temporary one; loading from it read-only, new code is not cached")
    return CacheLocation(None, False, preferred,
                         f"cannot write the numba cache directory {preferred} nor a temporary "
                         "one; compiling without caching")


def _touch_and_prune(base: Path, keep: Path) -> None:
    try:
        os.utime(keep)  # in use: not stale for other versions' pruning
    except OSError:
        pass
    _prune(base, keep)


def _prune(base: Path, keep: Path) -> None:
    now = time.time()
    try:
        entries = list(base.iterdir())
    except OSError:
        return
    for d in entries:
        try:
            if d != keep and d.is_dir() and now - d.stat().st_mtime > STALE_AFTER_S:
                shutil.rmtree(d, ignore_errors=True)
        except OSError:
            pass


def cache_location() -> CacheLocation:
    """The resolved :class:`CacheLocation` (resolved on first use, warns once if degraded)."""
    global _LOCATION
    with _LOCK:
        if _LOCATION is None:
            _LOCATION = _resolve()
            if _LOCATION.note:
                _warn_once("location", f"dynsurf: {_LOCATION.note}")
        return _LOCATION


def cache_root() -> Path:
    """Directory of dynsurf's numba cache and generated plants (see the module docstring).

    Returns
    -------
    Path
        The writable keyed directory, its per-user temporary fallback, or (when nothing is
        writable) the existing read-only keyed directory.

    Raises
    ------
    OSError
        When there is no usable directory at all (dynsurf then compiles without caching).
    """
    loc = cache_location()
    if loc.root is None:
        raise OSError(f"no usable directory for dynsurf's compiled code ({loc.note})")
    return loc.root


def _numba_version() -> tuple[int, ...]:
    import numba

    parts: list[int] = []
    for piece in numba.__version__.split(".")[:2]:
        digits = "".join(ch for ch in piece if ch.isdigit())
        parts.append(int(digits or 0))
    return tuple(parts)


def _inside(path: str, folder: Path) -> bool:
    return path.startswith(str(folder).rstrip(os.sep) + os.sep)


def _cache_path_for(py_file: str, subpath: Any) -> str | None:
    """Cache directory of a dynsurf or generated-plant source file, else ``None``."""
    if not os.path.isfile(py_file):
        return None
    real = os.path.realpath(py_file)
    loc = cache_location()
    root = loc.root if loc.root is not None else loc.preferred
    if _inside(real, _PKG):
        return str(root / subpath(py_file))
    if loc.root is not None and _inside(real, Path(os.path.realpath(root / GENERATED_SUBDIR))):
        return str(root / GENERATED_NUMBA_SUBDIR)
    return None


def _make_locator(caching: Any) -> type:
    """The locator class (built here: its bases live in numba's private module)."""

    class DynsurfCacheLocator(caching._SourceFileBackedLocatorMixin, caching._CacheLocator):
        """Place dynsurf's and generated plants' functions under :func:`cache_root`."""

        def __init__(self, py_func: Any, py_file: str, cache_path: str) -> None:
            self._py_file = py_file
            self._lineno = py_func.__code__.co_firstlineno
            self._cache_path = cache_path

        def get_cache_path(self) -> str:
            return self._cache_path

        @classmethod
        def from_function(cls, py_func: Any, py_file: str) -> DynsurfCacheLocator | None:
            path = _cache_path_for(py_file, cls.get_suitable_cache_subpath)
            return None if path is None else cls(py_func, py_file, path)

    return DynsurfCacheLocator


def _set_aside(cache: Any, exc: BaseException) -> None:
    """Rename the index and data files of ``cache``'s function to ``*.corrupt``."""
    index = str(cache._cache_file._index_path)
    pattern = os.path.join(glob.escape(str(cache._cache_path)),
                           glob.escape(cache._impl.filename_base) + ".*.nbc")
    moved = 0
    for f in [index, *glob.glob(pattern)]:
        try:
            os.replace(f, f + ".corrupt")
            moved += 1
        except OSError:
            pass
    what = f"{type(exc).__name__}: {exc}"[:160]
    done = "set it aside (*.corrupt) and" if moved else "could not set it aside;"
    _warn_once("corrupt", f"dynsurf: unreadable numba cache entry {index} ({what}); {done} "
                          "recompiling (further bad entries in this run are handled silently)")


def _install_hooks(caching: Any, locator: type) -> None:
    impl = getattr(caching, "CacheImpl", None) or caching._CacheImpl
    cache_cls = caching.Cache
    original_load = cache_cls.load_overload
    original_save = cache_cls.save_overload

    def ours(cache: Any) -> bool:
        return isinstance(getattr(getattr(cache, "_impl", None), "locator", None), locator)

    @functools.wraps(original_load)
    def load_overload(self: Any, sig: Any, target_context: Any) -> Any:
        if not ours(self):
            return original_load(self, sig, target_context)
        if cache_location().root is None:
            return None
        try:
            return original_load(self, sig, target_context)
        except Exception as exc:  # any unreadable entry is a miss
            with _LOCK:
                _set_aside(self, exc)
            return None

    @functools.wraps(original_save)
    def save_overload(self: Any, sig: Any, data: Any) -> None:
        if not ours(self):
            return original_save(self, sig, data)
        if not cache_location().writable:
            return None
        try:
            return original_save(self, sig, data)
        except Exception as exc:  # failing to cache must not fail the run
            what = f"{type(exc).__name__}: {exc}"[:160]
            _warn_once("save", f"dynsurf: could not save to the numba cache "
                               f"{cache_location().root} ({what}); continuing without caching")
            return None

    load_overload.__dynsurf_hook__ = True  # type: ignore[attr-defined]
    cache_cls.load_overload = load_overload
    cache_cls.save_overload = save_overload
    impl._locator_classes = [locator, *impl._locator_classes]


def _hook_numba() -> bool:
    """Install the locator and the guarded load/save; False when numba's internals differ."""
    global _HOOKED
    with _LOCK:
        if _HOOKED:
            return True
        try:
            if _numba_version() < MIN_NUMBA:
                return False
            from numba.core import caching

            impl = getattr(caching, "CacheImpl", None) or getattr(caching, "_CacheImpl", None)
            needed = (caching._CacheLocator, caching._SourceFileBackedLocatorMixin,
                      caching.Cache.load_overload, caching.Cache.save_overload,
                      caching.IndexDataCacheFile)
            if impl is None or not isinstance(getattr(impl, "_locator_classes", None), list) \
                    or not all(needed):
                return False
            if getattr(caching.Cache.load_overload, "__dynsurf_hook__", False):
                _HOOKED = True  # the module was reloaded: numba is already hooked
                return True
            _install_hooks(caching, _make_locator(caching))
        except Exception:  # never fail the import over caching
            return False
        _HOOKED = True
        return True


def configure() -> str | None:
    """Resolve dynsurf's cache directory and hook numba's caching to use it.

    Returns
    -------
    str or None
        The directory dynsurf's compiled code is cached in (``None``: not cached).
    """
    try:
        loc = cache_location()
    except Exception as exc:  # a broken environment must not break the import
        _warn_once("resolve", f"dynsurf: could not resolve a numba cache directory ({exc})")
        return None
    if _hook_numba():
        return None if loc.root is None else str(loc.root)
    # Old behaviour: point numba's global cache directory at the keyed one.
    try:
        import numba

        if loc.writable and loc.root is not None and not numba.config.CACHE_DIR:
            numba.config.CACHE_DIR = str(loc.root)
            _warn_once("fallback", f"dynsurf: numba {numba.__version__}'s caching internals "
                                   "are not the ones dynsurf hooks; set numba.config.CACHE_DIR "
                                   f"to {loc.root} instead")
    except Exception:
        return None
    return None if loc.root is None else str(loc.root)
