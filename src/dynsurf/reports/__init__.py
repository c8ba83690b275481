"""Reports a person reads: one self-contained HTML page and its Markdown variant.

``dynsurf reproduce`` writes ``report.html`` and ``report.md`` beside ``metrics.csv``;
``dynsurf report DIR`` builds them for any output folder of ``reproduce``, ``run``, ``sweep``,
``tune`` or ``calibrate`` (the kind is told from the files there,
:func:`dynsurf.reports.collect.detect`).

Layers: :mod:`~dynsurf.reports.collect` reads a folder into a
:class:`~dynsurf.reports.model.Report` (figures drawn by
:mod:`~dynsurf.reports.study_figures` and :mod:`~dynsurf.reports.figures`);
:mod:`~dynsurf.reports.html` and :mod:`~dynsurf.reports.markdown` render it.

Examples
--------
>>> from dynsurf.reports import write_report
>>> write_report("out")                      # doctest: +SKIP
[PosixPath('out/report.html'), PosixPath('out/report.md')]
"""

from __future__ import annotations

import os
from pathlib import Path

from dynsurf.reports.collect import KINDS, ReportError, build, detect
from dynsurf.reports.model import Figure, Section

__all__ = ["KINDS", "ReportError", "build", "detect", "write_report"]

#: File names of the two variants, written into the output folder.
HTML_NAME = "report.html"
MARKDOWN_NAME = "report.md"


def _relink(sections: list[Section], src: Path, dest: Path) -> None:
    """Make the figure links of ``sections`` (relative to ``src``) relative to ``dest``."""
    for sec in sections:
        for b in sec.blocks:
            if isinstance(b, Figure) and b.file:
                b.file = os.path.relpath((src / b.file).resolve(), dest.resolve()
                                         ).replace(os.sep, "/")
        _relink(sec.children, src, dest)


def write_report(directory: str | Path, command: str | None = None, *,
                 out: str | Path | None = None, figures: bool = True) -> list[Path]:
    """Build the report of ``directory`` and write ``report.html`` and ``report.md``.

    Parameters
    ----------
    directory : str or Path
        An output folder (:func:`detect`).
    command : str, optional
        The command line recorded in the provenance.
    out : str or Path, optional
        Folder to write the two files into (default: ``directory``).  The Markdown links
        the figure files relative to it.
    figures : bool
        Draw the figures (off: tables and text only).

    Returns
    -------
    list of Path
        The HTML file and the Markdown file.

    Raises
    ------
    ReportError
        Not an output folder, or one of its files is unreadable (one line).
    dynsurf.core.atomic.OutputError
        A file could not be written (one line naming it); both appear together or neither.
    """
    from dynsurf.core.atomic import FileSet
    from dynsurf.reports import html, markdown

    rep = build(directory, command, figures=figures)
    dest = Path(out) if out is not None else Path(directory)
    if dest.resolve() != Path(directory).resolve():
        _relink(rep.sections, Path(directory), dest)
    with FileSet() as fs:
        h = fs.write_text(dest / HTML_NAME, html.render(rep))
        m = fs.write_text(dest / MARKDOWN_NAME, markdown.render(rep))
    return [h, m]
