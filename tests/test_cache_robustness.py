"""dynsurf's numba cache survives read-only homes and installs, corrupt entries, and leaves the
user's own numba caching alone (``src/dynsurf/_numba_cache.py``, issue 10 items 1-2).

Every scenario runs in a fresh subprocess on a *snapshot copy* of the package (other edits to
the tree while the tests run would otherwise change the source hash and the cache key).  File
permissions are what make a directory read-only here; as root (which ``chmod`` does not stop)
the children run under ``setpriv`` without the capabilities that bypass file permissions
(``CAP_DAC_OVERRIDE``, ``CAP_DAC_READ_SEARCH``, ``CAP_FOWNER``), and the tests are skipped
when that is not possible.
"""

from __future__ import annotations

import json
import os
import pickle
import re
import shutil
import stat
import subprocess
import sys
import tempfile
import textwrap
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

SRC_PKG = Path(__file__).resolve().parents[1] / "src" / "dynsurf"

#: The smallest run that compiles (or loads) the P1 kernel and a generated plant.
RUN = textwrap.dedent("""
    import dynsurf as ds
    from dynsurf import _numba_cache as nc
    sc = ds.scenario("chen2016/smd-case1").with_(
        **{"simulation.t_final": 0.05, "simulation.dt": 1e-3})
    res = ds.simulate(sc, record=False)
    print("ROOT=" + str(nc.cache_location().root))
    print("STATUS=" + str(int(res.status.code)))
""")

#: Makes every temporary directory read-only for the child (the "nothing writable" case).
NO_TMP = "import tempfile; tempfile.tempdir = {ro!r}\n"


@dataclass(frozen=True)
class Sandbox:
    """Directories shared by the tests, and who the children run as."""

    base: Path
    site_ro: Path  # snapshot of the package, read-only for the child
    site_rw: Path  # a second snapshot, writable by the child
    home_ro: Path  # empty, read-only HOME
    prefix: tuple[str, ...]  # runs a child so that file permissions apply to it


@dataclass(frozen=True)
class Warm:
    """A cache warmed by one run (keep it pristine: copy it before changing it)."""

    xdg: Path
    root: Path


def _walk_files(top: Path) -> set[str]:
    return {str(p.relative_to(top)) for p in top.rglob("*") if p.is_file()}


def _set_tree_mode(top: Path, writable: bool) -> None:
    for p in [top, *top.rglob("*")]:
        if p.is_symlink():
            continue
        mode = p.stat().st_mode
        mode = mode | stat.S_IWUSR if writable else mode & ~(stat.S_IWUSR | stat.S_IWGRP
                                                             | stat.S_IWOTH)
        os.chmod(p, mode)


def _give(*paths: Path) -> None:
    """Create ``paths``, writable by the child (it runs as this user)."""
    for top in paths:
        top.mkdir(parents=True, exist_ok=True)
        _set_tree_mode(top, writable=True)


def _env(sb: Sandbox, site: Path, tmp: Path, *, xdg: Path | None = None,
         numba_cache: Path | None = None) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(("NUMBA_", "XDG_", "PYTHON", "MPL"))}
    env.update(HOME=str(sb.home_ro), TMPDIR=str(tmp), PYTHONPATH=str(site),
               PYTHONDONTWRITEBYTECODE="1", MPLBACKEND="Agg")
    if xdg is not None:
        env["XDG_CACHE_HOME"] = str(xdg)
    if numba_cache is not None:
        env["NUMBA_CACHE_DIR"] = str(numba_cache)
    return env


def _run(sb: Sandbox, code: str, env: dict[str, str], restricted: bool = True,
         debug: bool = False) -> subprocess.CompletedProcess[str]:
    if debug:  # numba prints every cache load and save
        env = {**env, "NUMBA_DEBUG_CACHE": "1"}
    cmd = [*(sb.prefix if restricted else ()), sys.executable, "-c", code]
    return subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=sb.base,
                          timeout=600)


def _ok(out: subprocess.CompletedProcess[str]) -> dict[str, str]:
    assert out.returncode == 0, out.stderr[-3000:]
    assert "Traceback" not in out.stderr, out.stderr[-3000:]
    got = dict(line.split("=", 1) for line in out.stdout.splitlines() if "=" in line)
    assert got.get("STATUS", "0") == "0", out.stdout
    return got


def _cache_warnings(out: subprocess.CompletedProcess[str]) -> list[str]:
    return [line for line in out.stderr.splitlines() if "CacheWarning" in line]


def _restricted_prefix() -> tuple[str, ...]:
    if os.geteuid() != 0:
        return ()
    setpriv = shutil.which("setpriv")
    if setpriv is None:
        pytest.skip("running as root without setpriv: chmod cannot make a directory "
                    "read-only for the child")
    return (setpriv, "--bounding-set=-dac_override,-dac_read_search,-fowner", "--")


@pytest.fixture(scope="module")
def sandbox() -> Iterator[Sandbox]:
    prefix = _restricted_prefix()
    base = Path(tempfile.mkdtemp(prefix="dynsurf-cache-test-"))
    try:
        ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.nbi", "*.nbc")
        site_ro = base / "site_ro"
        shutil.copytree(SRC_PKG, site_ro / "dynsurf", ignore=ignore)
        site_rw = base / "site_rw"
        shutil.copytree(site_ro, site_rw)
        home_ro = base / "home_ro"
        home_ro.mkdir()
        sb = Sandbox(base, site_ro, site_rw, home_ro, prefix)
        _give(site_rw)
        _set_tree_mode(site_ro, writable=False)
        os.chmod(home_ro, 0o555)
        probe = _run(sb, f"open({str(home_ro / 'x')!r}, 'w')", _env(sb, site_ro, base))
        if probe.returncode == 0:
            pytest.skip(f"a read-only directory is still writable by the child ({prefix})")
        yield sb
    finally:
        _set_tree_mode(base, writable=True)
        shutil.rmtree(base, ignore_errors=True)


@pytest.fixture(scope="module")
def warm(sandbox: Sandbox) -> Warm:
    xdg, tmp = sandbox.base / "xdg_warm", sandbox.base / "tmp_warm"
    _give(xdg, tmp)
    out = _run(sandbox, RUN, _env(sandbox, sandbox.site_ro, tmp, xdg=xdg))
    got = _ok(out)
    assert _cache_warnings(out) == [], out.stderr
    root = Path(got["ROOT"])
    assert root.parent == xdg / "dynsurf" / "numba", root
    assert list(root.rglob("*.nbi")), "the warm-up run cached nothing"
    return Warm(xdg, root)


def _read_only_copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    _set_tree_mode(dst, writable=False)
    return dst


@pytest.mark.slow
def test_read_only_home_falls_back_and_never_writes_into_the_package(sandbox: Sandbox) -> None:
    """Read-only HOME, no XDG_CACHE_HOME, a *writable* package: a per-user temp cache."""
    tmp = sandbox.base / "tmp_home"
    _give(tmp)
    before = _walk_files(sandbox.site_rw)
    out = _run(sandbox, RUN, _env(sandbox, sandbox.site_rw, tmp))
    got = _ok(out)
    assert _walk_files(sandbox.site_rw) == before, "files were written into the package"
    warned = _cache_warnings(out)
    assert len(warned) == 1, out.stderr
    preferred = sandbox.home_ro / ".cache" / "dynsurf" / "numba"
    root = Path(got["ROOT"])
    assert root.parent == tmp / f"dynsurf-{os.getuid()}" / "numba", root
    assert str(preferred) in warned[0] and str(root) in warned[0], warned
    assert list(root.rglob("*.nbi")) and list((root / "plants").glob("plant_*.py"))


@pytest.mark.slow
def test_read_only_install_and_warm_read_only_cache_are_copied_once(sandbox: Sandbox,
                                                                     warm: Warm) -> None:
    """Read-only package and a complete read-only cache: copied to the temp fallback, warm."""
    xdg = _read_only_copy(warm.xdg, sandbox.base / "xdg_ro")
    tmp = sandbox.base / "tmp_ro"
    _give(tmp)
    out = _run(sandbox, RUN, _env(sandbox, sandbox.site_ro, tmp, xdg=xdg))
    got = _ok(out)
    warned = _cache_warnings(out)
    ro_root = xdg / "dynsurf" / "numba" / warm.root.name
    root = Path(got["ROOT"])
    assert len(warned) == 1 and str(ro_root) in warned[0] and str(root) in warned[0], warned
    assert "copied" in warned[0], warned
    assert root != ro_root and root.name == ro_root.name
    # Warm: the copy is exactly the read-only cache, nothing was recompiled or re-saved.
    assert _walk_files(root) == _walk_files(ro_root)
    for f in ro_root.rglob("*.nbi"):
        assert (root / f.relative_to(ro_root)).read_bytes() == f.read_bytes(), f
    # A second run reuses the copy (and still says which directory it uses).
    again = _run(sandbox, RUN, _env(sandbox, sandbox.site_ro, tmp, xdg=xdg))
    _ok(again)
    assert len(_cache_warnings(again)) == 1 and "copied" not in _cache_warnings(again)[0]


def test_nothing_writable_loads_the_read_only_cache_without_saving(sandbox: Sandbox,
                                                                    warm: Warm) -> None:
    """No writable cache nor temporary directory: the read-only cache is loaded in place."""
    xdg = _read_only_copy(warm.xdg, sandbox.base / "xdg_ro2")
    tmp_ro = sandbox.base / "tmp_unwritable"
    tmp_ro.mkdir()
    os.chmod(tmp_ro, 0o555)
    code = NO_TMP.format(ro=str(tmp_ro)) + RUN
    out = _run(sandbox, code, _env(sandbox, sandbox.site_ro, tmp_ro, xdg=xdg))
    got = _ok(out)
    ro_root = xdg / "dynsurf" / "numba" / warm.root.name
    assert Path(got["ROOT"]) == ro_root
    warned = _cache_warnings(out)
    assert len(warned) == 1 and "read-only" in warned[0], out.stderr
    assert list(tmp_ro.iterdir()) == []


@pytest.mark.slow
def test_corrupt_entries_are_set_aside_and_rebuilt(sandbox: Sandbox) -> None:
    """A truncated .nbc and an empty .nbi: one warning, the run succeeds, entries rebuilt."""
    xdg, tmp = sandbox.base / "xdg_corrupt", sandbox.base / "tmp_corrupt"
    _give(xdg, tmp)
    env = _env(sandbox, sandbox.site_ro, tmp, xdg=xdg)
    _ok(_run(sandbox, RUN, env))  # warm-up in place (a copied cache is tested above)
    probe = _run(sandbox, RUN, env, debug=True)
    loaded = sorted(set(re.findall(r"data loaded from '([^']+\.nbc)'", probe.stdout)))
    assert len(loaded) >= 2, probe.stdout[-2000:]
    nbc = Path(loaded[0])
    nbi = Path(re.sub(r"\.\d+\.nbc$", ".nbi", loaded[1]))
    full = nbc.stat().st_size
    with open(nbc, "r+b") as fh:
        fh.truncate(full // 2)
    nbi.write_bytes(b"")

    out = _run(sandbox, RUN, env)
    _ok(out)
    warned = _cache_warnings(out)
    assert len(warned) == 1 and "unreadable numba cache entry" in warned[0], out.stderr
    assert nbc.stat().st_size > full // 2, "the truncated data file was not rebuilt"
    with open(nbi, "rb") as fh:  # the emptied index was rebuilt and reads back
        assert pickle.load(fh)  # numba's version string, then the pickled index
    assert list(nbc.parent.glob("*.corrupt")) and list(nbi.parent.glob("*.corrupt"))
    again = _run(sandbox, RUN, env)
    _ok(again)
    assert _cache_warnings(again) == [], again.stderr


USER_CODE = textwrap.dedent("""
    import json, sys, numba
    before = numba.config.CACHE_DIR
    info = {{}}
    if {with_dynsurf}:
        import dynsurf
        from dynsurf import metrics, _numba_cache as nc
        info["root"] = str(nc.cache_root())
        info["dynsurf_fn"] = metrics.acc_start._cache.cache_path
    sys.path.insert(0, {moddir!r})
    import usermod
    assert usermod.f(1.0) == 2.0
    info.update(before=before, after=numba.config.CACHE_DIR, user=usermod.f._cache.cache_path)
    print("INFO=" + json.dumps(info))
""")


@pytest.mark.parametrize("numba_cache_dir", [False, True], ids=["default", "NUMBA_CACHE_DIR"])
def test_user_functions_cache_where_numba_would_without_dynsurf(sandbox: Sandbox,
                                                                numba_cache_dir: bool,
                                                                tmp_path: Path) -> None:
    """``import dynsurf`` leaves numba.config.CACHE_DIR and the user's functions alone."""
    moddir = tmp_path / "user"
    moddir.mkdir()
    (moddir / "usermod.py").write_text(
        "from numba import njit\n\n\n@njit(cache=True)\ndef f(x):\n    return x + 1.0\n")
    user_cache = tmp_path / "numba-cache" if numba_cache_dir else None
    env = _env(sandbox, sandbox.site_ro, tmp_path, xdg=tmp_path / "xdg", numba_cache=user_cache)
    infos = []
    for with_dynsurf in (False, True):
        shutil.rmtree(moddir / "__pycache__", ignore_errors=True)
        if user_cache is not None:
            shutil.rmtree(user_cache, ignore_errors=True)
        out = _run(sandbox, USER_CODE.format(with_dynsurf=with_dynsurf, moddir=str(moddir)),
                   env, restricted=False)
        infos.append(json.loads(_ok(out)["INFO"]))
    plain, with_ds = infos
    assert with_ds["before"] == with_ds["after"] == plain["after"], infos
    assert with_ds["before"] == (str(user_cache) if user_cache else ""), infos
    assert with_ds["user"] == plain["user"], infos  # where numba puts it without dynsurf
    assert list(Path(with_ds["user"]).glob("usermod.f-*.nbi")), "the user function not cached"
    root = Path(with_ds["root"])
    assert Path(with_ds["dynsurf_fn"]).parent == root, infos
    assert not list(root.rglob("usermod*")), "the user's function was cached in dynsurf's dir"
    if user_cache is not None:  # dynsurf keeps respecting NUMBA_CACHE_DIR for its own code
        assert root.parent == user_cache / "dynsurf", infos
    else:
        assert root.parent == tmp_path / "xdg" / "dynsurf" / "numba", infos


def test_unknown_numba_internals_fall_back_to_the_old_behaviour(sandbox: Sandbox,
                                                                tmp_path: Path) -> None:
    """If numba's caching module lacks a hooked name, the import still works (old scheme)."""
    code = textwrap.dedent("""
        from numba.core import caching
        del caching._SourceFileBackedLocatorMixin
        import numba, dynsurf
        from dynsurf import _numba_cache as nc
        print("CACHE_DIR=" + numba.config.CACHE_DIR)
        print("ROOT=" + str(nc.cache_location().root))
    """)
    env = _env(sandbox, sandbox.site_ro, tmp_path, xdg=tmp_path / "xdg")
    out = _run(sandbox, code, env, restricted=False)
    got = _ok(out)
    warned = _cache_warnings(out)
    assert len(warned) == 1 and "caching internals" in warned[0], out.stderr
    assert got["CACHE_DIR"] == got["ROOT"] != "None", got
