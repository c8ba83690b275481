"""A sweep on a Dask LocalCluster completes with every row when a worker process is killed."""

from __future__ import annotations

import os
import signal

import pytest

from dynsurf.sweeps import read_results, run_sweep

distributed = pytest.importorskip("distributed")
pytest.importorskip("pyarrow")

SPEC = """
name = "dask-kill"
base = "chen2016/smd-case1"
mode = "random"
n = 16
seed = 5
chunk_size = 2
metrics = ["IAE"]

[set]
"simulation.t_final" = 1.0

[[params]]
path = "plant.params.k"
distribution = { kind = "uniform", low = 2.625, high = 4.875 }
"""


def test_dask_sweep_survives_a_killed_worker(tmp_path):
    spec = tmp_path / "sweep.toml"
    spec.write_text(SPEC, encoding="utf-8")
    ref = tmp_path / "ref"
    run_sweep(spec, ref, workers=0, progress=False)
    killed: list[int] = []
    had_work: list[bool] = []
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None, silence_logs=40) as cluster, \
            distributed.Client(cluster) as client:
        pids = client.run(os.getpid)                 # worker address -> process id

        def kill_one(chunk: int, done: int) -> None:
            if killed:
                return
            busy = [w for w, keys in client.processing().items() if keys]
            had_work.append(bool(busy))
            pid = pids[(busy or list(pids))[0]]
            os.kill(pid, signal.SIGKILL)             # the worker process, mid-sweep
            killed.append(pid)

        rep = run_sweep(spec, tmp_path / "out", scheduler=client, progress=False,
                        on_chunk=kill_one)
    assert killed and had_work == [True]             # it died holding chunks
    assert rep.complete and not rep.failed, rep.failed
    got = read_results(tmp_path / "out").to_pydict()
    want = read_results(ref).to_pydict()
    assert got["run_id"] == list(range(16))
    assert got["IAE"] == want["IAE"] and got["plant.params.k"] == want["plant.params.k"]
