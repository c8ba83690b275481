"""Small text and HTML summaries of library objects (their ``repr`` and ``_repr_html_``).

Shared by :class:`~dynsurf.Scenario`, :class:`~dynsurf.Result` and
:class:`~dynsurf.BatchResult`, so that a notebook shows each as a few lines or a small
table, never a dump of every field.
"""

from __future__ import annotations

import html
import math
from collections.abc import Iterable, Sequence

#: Longest ``repr`` line before the summary is cut (an ellipsis marks the cut).
REPR_WIDTH = 200


def short_list(items: Sequence[str], keep: int = 6) -> str:
    """``"a, b, c, … (+4)"``: the first ``keep`` items and how many more there are."""
    items = list(items)
    head = ", ".join(items[:keep])
    return head if len(items) <= keep else f"{head}, … (+{len(items) - keep})"


def num(v: float) -> str:
    """A number in 4 significant digits (``nan``/``inf`` spelled out)."""
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)
    return f"{v:.4g}"


def one_line(kind: str, title: str, parts: Iterable[str]) -> str:
    """``<kind title: part · part · …>``, cut to :data:`REPR_WIDTH` characters."""
    text = f"<{kind} {title}: " + " · ".join(p for p in parts if p) + ">"
    return text if len(text) <= REPR_WIDTH else text[:REPR_WIDTH - 2] + "…>"


def html_table(caption: str, rows: Iterable[tuple[str, str]]) -> str:
    """A two-column HTML table (field, value) with a caption; every text is escaped."""
    body = "".join(f"<tr><th style='text-align:left'>{html.escape(k)}</th>"
                   f"<td style='text-align:left'>{html.escape(v)}</td></tr>" for k, v in rows)
    return (f"<table class='dynsurf'><caption style='text-align:left'><b>"
            f"{html.escape(caption)}</b></caption>{body}</table>")
