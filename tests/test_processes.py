"""No dynsurf command leaves a process behind: SIGINT, SIGTERM or SIGKILL of the parent only.

Each command runs in a new session (``start_new_session=True``), so every process it starts,
however deep, carries the session id of the parent: ``/proc/*/stat`` lists them.  Once the
children are running, one signal goes to the parent alone, and within :data:`GRACE_S` seconds
no process of the session may remain (zombies waiting for a reaper are not processes that
run or hold memory, and are not counted).  Whatever happens, the session is killed at the end.

Commands: ``dynsurf sweep`` with two local workers; ``dynsurf reproduce`` (two forked studies,
and the P1 study forks its own pool of two workers); ``dynsurf reproduce chen2016`` (one
study in the parent process, with its pool of two forked workers).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from conftest import linear_base_toml

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"),
                                reason="reads the process table in /proc")

#: Seconds the processes of the session get to end once the parent got its signal.
GRACE_S = 10.0
#: Seconds a command gets to start its children (numba may compile on a cold cache).
START_S = 150.0

BASE = linear_base_toml(2.0)

# 200 runs of 2e5 steps (about 0.15 s each): some 15 s of work for two workers
LONG_SWEEP = """
name = "long"
base = "base.toml"
mode = "random"
n = 200
seed = 1
chunk_size = 4
metrics = ["IAE"]

[set]
"simulation.t_final" = 200.0

[[params]]
path = "plant.params.a1"
distribution = { kind = "uniform", low = 0.0, high = 1.0 }
"""

DYNSURF = [sys.executable, "-c", "import sys; from dynsurf.cli import main; sys.exit(main())"]


def session_processes(sid: int) -> list[tuple[int, int, str]]:
    """``(pid, ppid, name)`` of every live (not zombie) process of session ``sid``."""
    out = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path("/proc", entry, "stat").read_text()
        except OSError:  # ended meanwhile
            continue
        name = stat[stat.index("(") + 1:stat.rindex(")")]
        state, ppid, _pgrp, session = stat[stat.rindex(")") + 2:].split()[:4]
        if int(session) == sid and state not in ("Z", "X"):
            out.append((int(entry), int(ppid), name))
    return out


def _kill_session(sid: int) -> None:
    for pid, _, _ in session_processes(sid):
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass


def _start(command: str,
           tmp_path: Path) -> tuple[subprocess.Popen, Callable[[list], bool]]:
    """Start ``command``; return it and a predicate: its children are at work."""
    env = {k: v for k, v in os.environ.items() if k not in ("DYNSURF_QUICK", "DYNSURF_WORKERS")}
    out = tmp_path / "out"
    if command == "sweep":
        (tmp_path / "base.toml").write_text(BASE, encoding="utf-8")
        (tmp_path / "sweep.toml").write_text(LONG_SWEEP, encoding="utf-8")
        args = ["sweep", str(tmp_path / "sweep.toml"), "--out", str(out), "--workers", "2",
                "--no-progress"]

        def started(procs: list) -> bool:  # a chunk is written: the pool is at work
            return len(procs) >= 3 and any((out / "runs").glob("chunk-*.parquet"))
    else:
        env["DYNSURF_WORKERS"] = "2"  # the P1 study forks a pool of two workers
        args = ["reproduce", *command.split()[1:], "--out", str(out)]
        want = 5 if command == "reproduce" else 3  # parent, studies, the P1 pool

        def started(procs: list) -> bool:
            return len(procs) >= want
    with open(tmp_path / "stdout", "wb") as so, open(tmp_path / "stderr", "wb") as se:
        proc = subprocess.Popen([*DYNSURF, *args], cwd=tmp_path, env=env, stdout=so,
                                stderr=se, stdin=subprocess.DEVNULL, start_new_session=True)
    return proc, started


COMMANDS = ["sweep", "reproduce", "reproduce chen2016"]
SIGNALS = [(signal.SIGINT, 130, "dynsurf: interrupted"),
           (signal.SIGTERM, 143, "dynsurf: terminated by SIGTERM"),
           (signal.SIGKILL, -signal.SIGKILL, None)]


@pytest.mark.parametrize("sig, code, message", SIGNALS, ids=[s[0].name for s in SIGNALS])
@pytest.mark.parametrize("command", COMMANDS)
def test_a_signal_to_the_parent_leaves_no_process_behind(tmp_path, command, sig, code,
                                                         message):
    proc, started = _start(command, tmp_path)
    sid = proc.pid  # the parent leads its new session
    try:
        t0 = time.monotonic()
        procs = session_processes(sid)
        while not started(procs) and proc.poll() is None and time.monotonic() - t0 < START_S:
            time.sleep(0.05)
            procs = session_processes(sid)
        err = (tmp_path / "stderr").read_text(errors="replace")
        assert proc.poll() is None, f"ended before the signal ({proc.returncode}): {err}"
        assert started(procs), f"children not started after {START_S} s: {procs}"
        kids = [p for p in procs if p[0] != sid]
        os.kill(proc.pid, sig)  # the parent only
        t1 = time.monotonic()
        rc = proc.wait(GRACE_S)
        left = session_processes(sid)
        while left and time.monotonic() - t1 < GRACE_S:
            time.sleep(0.05)
            left = session_processes(sid)
        assert not left, f"{len(left)} process(es) left {GRACE_S} s after {sig.name} " \
                         f"(had {kids}): {left}"
        err = (tmp_path / "stderr").read_text(errors="replace")
        assert rc == code, err
        if message is not None:
            assert "Traceback" not in err, err
            tail = err.rstrip().replace("\r", "\n").splitlines()[-1]
            assert tail.endswith(message) or tail.startswith(message), err
    finally:
        _kill_session(sid)
        if proc.poll() is None:
            proc.kill()
        proc.wait(30)


ORPHAN = """
import multiprocessing as mp, os, signal, sys, time
from dynsurf.studies import common
if sys.argv[1] == "watchdog":
    common._set_parent_death_signal = lambda sig: False  # as where prctl does not exist

def child():
    common.die_with_parent()
    time.sleep(120)

if __name__ == "__main__":
    p = mp.get_context("fork").Process(target=child)
    p.start()
    time.sleep(1.5)
    os.kill(os.getpid(), signal.SIGKILL)
"""


@pytest.mark.parametrize("how", ["prctl", "watchdog"])
def test_a_child_dies_with_its_killed_parent(tmp_path, how):
    script = tmp_path / "orphan.py"
    script.write_text(ORPHAN, encoding="utf-8")
    proc = subprocess.Popen([sys.executable, str(script), how], start_new_session=True,
                            stdin=subprocess.DEVNULL)
    try:
        assert proc.wait(60) == -signal.SIGKILL
        t0 = time.monotonic()
        while session_processes(proc.pid) and time.monotonic() - t0 < 5:
            time.sleep(0.05)
        assert not session_processes(proc.pid)
    finally:
        _kill_session(proc.pid)
        if proc.poll() is None:
            proc.kill()
        proc.wait(30)
