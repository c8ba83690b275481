"""The document a report is made of, independent of its output format.

:mod:`dynsurf.reports.collect` fills a :class:`Report` from an output folder;
:mod:`dynsurf.reports.html` and :mod:`dynsurf.reports.markdown` render the same document, so
the two files always say the same thing.  Every string here is plain text (never markup):
the renderers escape it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

#: Cell classes the renderers know: deviations from the paper (``dev-ok`` within
#: :data:`DEV_OK`, ``dev-warn`` within :data:`DEV_WARN`, ``dev-bad`` beyond), claim verdicts,
#: and run states.
CELL_CLASSES = ("", "num", "dev-ok", "dev-warn", "dev-bad", "holds", "fails", "tie", "na",
                "stopped", "tag")
#: Relative deviation from the paper's value still marked as agreeing (5 %).
DEV_OK = 0.05
#: Relative deviation marked as a warning (up to 25 %); beyond it a deviation is marked bad.
DEV_WARN = 0.25


@dataclass(frozen=True)
class Cell:
    """One table cell: its text and how to mark it (one of :data:`CELL_CLASSES`)."""

    text: str
    cls: str = ""


@dataclass
class Table:
    """A table with a header row; cells are :class:`Cell` or plain strings."""

    header: list[str]
    rows: list[list[Cell | str]]
    caption: str = ""
    note: str = ""


@dataclass
class Figure:
    """A figure: inline SVG markup, or PNG bytes, with its caption.

    Attributes
    ----------
    caption : str
        Plain text under the figure.
    svg : str, optional
        An ``<svg>`` element drawn by matplotlib (ids made unique per figure).
    png : bytes, optional
        A PNG file's bytes (embedded as a ``data:`` URI).
    file : str, optional
        The figure's file, relative to the report, for the Markdown variant (which links
        figures instead of embedding them).
    """

    caption: str
    svg: str | None = None
    png: bytes | None = None
    file: str | None = None


@dataclass
class Text:
    """A paragraph; ``cls`` is ``""``, ``"warning"`` or ``"muted"``."""

    text: str
    cls: str = ""


@dataclass
class Pre:
    """Preformatted text (e.g. the terminal tables), shown folded under ``summary``."""

    summary: str
    text: str


Block = Table | Figure | Text | Pre


@dataclass
class Section:
    """A titled part of the report; ``id`` is its anchor (``data-section`` in the HTML)."""

    id: str
    title: str
    blocks: list[Block] = field(default_factory=list)
    children: list[Section] = field(default_factory=list)


@dataclass
class Report:
    """A whole report: what folder, of which kind, and its sections (provenance last)."""

    title: str
    kind: str
    directory: str
    sections: list[Section] = field(default_factory=list)
    summary: list[Text] = field(default_factory=list)
