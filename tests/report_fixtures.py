"""One quick ``dynsurf reproduce all`` shared by the report tests (built once per session)."""

from __future__ import annotations

from pathlib import Path

_OUT: dict[str, Path] = {}


def quick_reproduce(tmp_path_factory) -> Path:
    """The output folder of ``dynsurf reproduce all --quick`` (which writes the report)."""
    if "out" not in _OUT:
        from dynsurf import cli

        out = tmp_path_factory.mktemp("report_quick") / "out"
        rc = cli.main(["reproduce", "all", "--quick", "--out", str(out)])
        assert rc == 0, rc
        _OUT["out"] = out
    return _OUT["out"]


#: A four-run grid sweep of the linear test plant (needs pyarrow).
SWEEP = """
name = "report-sweep"
base = "base.toml"
chunk_size = 2
metrics = ["IAE"]
[set]
"simulation.t_final" = 0.3
[[grid]]
path = "controller.scheme"
values = ["S1", "S3"]
[[grid]]
path = "controller.k[0]"
values = [2.0, 4.0]
"""


def small_sweep(tmp_path_factory) -> Path:
    """The results folder of a four-run sweep with its summary figures."""
    if "sweep" not in _OUT:
        from conftest import linear_base_toml
        from dynsurf.sweeps.cli import main as sweep_main

        d = tmp_path_factory.mktemp("report_sweep")
        (d / "base.toml").write_text(linear_base_toml(0.3), encoding="utf-8")
        (d / "sweep.toml").write_text(SWEEP, encoding="utf-8")
        out = d / "out"
        rc = sweep_main([str(d / "sweep.toml"), "--out", str(out), "--workers", "0",
                         "--no-progress"])
        assert rc == 0, rc
        _OUT["sweep"] = out
    return _OUT["sweep"]
