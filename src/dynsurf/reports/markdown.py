"""A :class:`~dynsurf.reports.model.Report` as GitHub-flavoured Markdown.

For pasting into an issue or a paper's supplement: the same sections and tables as the HTML
page, with marks as text (``✓`` agrees or holds, ``⚠`` deviates by more than
:data:`~dynsurf.reports.model.DEV_OK`, ``✗`` deviates beyond
:data:`~dynsurf.reports.model.DEV_WARN` or fails, ``≈`` tie).  Figures are not embedded:
each is linked to the figure file the command wrote (relative to the report), so a folder
uploaded as a whole shows them; the HTML report embeds them all.  Every piece of text is
escaped, so nothing in a scenario's description or note becomes markup.
"""

from __future__ import annotations

import re

from dynsurf.reports.model import Block, Cell, Figure, Pre, Report, Section, Table, Text

_SPECIAL = re.compile(r"([\\`*_\[\]<>|#~])")
#: Text marks of the cell classes.
MARKS = {"dev-ok": " ✓", "dev-warn": " ⚠", "dev-bad": " ✗", "holds": " ✓", "fails": " ✗",
         "tie": " ≈", "stopped": " ✗"}


def escape(text: object) -> str:
    """``text`` with Markdown's special characters backslash-escaped, on one line."""
    return _SPECIAL.sub(r"\\\1", " ".join(str(text).split()))


def _cell(c: Cell | str) -> str:
    cell = c if isinstance(c, Cell) else Cell(str(c))
    text = escape(cell.text) or " "
    if cell.cls in ("dev-bad", "fails"):
        text = f"**{text}**"
    return text + MARKS.get(cell.cls, "")


def _table(t: Table) -> str:
    out = []
    if t.caption:
        out.append(f"*{escape(t.caption)}*\n")
    head = [escape(h) or " " for h in t.header]
    out.append("| " + " | ".join(head) + " |")
    out.append("|" + "|".join("---" for _ in head) + "|")
    for row in t.rows:
        out.append("| " + " | ".join(_cell(c) for c in row) + " |")
    if t.note:
        out.append(f"\n{escape(t.note)}")
    return "\n".join(out)


def _figure(f: Figure) -> str:
    if f.file:
        return f"![{escape(f.caption)}]({f.file})"
    return f"*Figure: {escape(f.caption)} (embedded in report.html)*"


def _block(b: Block) -> str:
    if isinstance(b, Table):
        return _table(b)
    if isinstance(b, Figure):
        return _figure(b)
    if isinstance(b, Pre):
        fence = "~~~~" if "```" in b.text else "```"
        return (f"<details><summary>{escape(b.summary)}</summary>\n\n{fence}text\n"
                f"{b.text.rstrip()}\n{fence}\n\n</details>")
    if isinstance(b, Text):
        text = escape(b.text)
        return f"> **{text}**" if b.cls == "warning" else text
    raise TypeError(f"unknown report block {type(b).__name__}")


def _section(s: Section, level: int) -> str:
    out = [f"{'#' * min(level, 6)} {escape(s.title)}"]
    out += [_block(b) for b in s.blocks]
    out += [_section(c, level + 1) for c in s.children]
    return "\n\n".join(out)


def render(rep: Report) -> str:
    """The report as Markdown text."""
    parts = [f"# {escape(rep.title)}",
             f"Report of the {escape(rep.kind)} output folder {escape(rep.directory)}, written "
             "by dynsurf (figures: see report.html).",
             "Marks: ✓ agrees or holds, ⚠ deviates (warning), ✗ deviates or fails, ≈ tie."]
    parts += [_block(t) for t in rep.summary]
    parts += [_section(s, 2) for s in rep.sections]
    return "\n\n".join(parts) + "\n"
