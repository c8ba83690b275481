"""What every paper study returns, and the shared ``metrics.csv`` writer."""

from __future__ import annotations

import csv
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

Progress = Callable[[str], None]

#: Column order of ``metrics.csv``: P1 columns first, then P2 columns; a row leaves the
#: columns of the other paper empty.
P1_COLUMNS = ["study", "case", "scheme", "v_max", "horizon", "dt", "IAE", "ISDE", "IAV", "ISDV",
              "paper_IAE", "paper_ISDE", "paper_IAV", "paper_ISDV"]
P2_COLUMNS = ["subsystem", "min_margin", "min_rel_margin", "t_min_margin", "t_first_violation",
              "t_end", "max_abs_v", "max_abs_u", "rms_e_last5", "guard_steps"]
EXTRA_COLUMNS = ["status", "status_message"]


@dataclass
class StudyOutput:
    """Result of one paper reproduction.

    Attributes
    ----------
    rows : list of dict
        One row per run (P1) or per run and subsystem (P2), keyed by the column names above.
    text : str
        The tables as printed to the terminal.
    files : list of Path
        Figures, time series and reports written.
    """

    rows: list[dict[str, Any]] = field(default_factory=list)
    text: str = ""
    files: list[Path] = field(default_factory=list)


def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return "" if math.isnan(v) else f"{v:.10g}"
    return str(v)


def write_metrics_csv(rows: list[dict[str, Any]], path: Path) -> Path:
    """Write rows with the fixed column order (unknown keys appended at the end)."""
    cols = list(P1_COLUMNS)
    if any("subsystem" in r for r in rows):
        cols += P2_COLUMNS
    cols += EXTRA_COLUMNS
    for r in rows:
        for k in r:
            if k not in cols:
                cols.append(k)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="", encoding="utf-8") as fh:
        wr = csv.writer(fh)
        wr.writerow(cols)
        for r in rows:
            wr.writerow([_cell(r.get(c)) for c in cols])
    return path
