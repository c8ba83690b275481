"""A :class:`~dynsurf.reports.model.Report` as one self-contained HTML file.

Built with the standard library (:func:`html.escape` on every piece of text): the page needs no
network, no script and no external style sheet.  Figures are inline SVG (PNG figures of
sweeps and tuning as ``data:`` URIs).  The style sheet is responsive: the text column is at
most about 75 characters wide on a laptop, the figures scale to the width of a phone, and wide
tables scroll sideways inside their own box instead of widening the page.

Every section is an ``<section id="…" data-section="…">`` (its :attr:`Section.id`), so tests
and links can find it.
"""

from __future__ import annotations

from html import escape

from dynsurf.reports.collect import png_data_uri
from dynsurf.reports.model import Block, Cell, Figure, Pre, Report, Section, Table, Text

#: The whole style sheet (inline).
CSS = """
:root { --fg: #1b1f24; --muted: #57606a; --line: #d0d7de; --bg: #ffffff; --alt: #f6f8fa;
  --ok: #dafbe1; --okfg: #116329; --warn: #fff8c5; --warnfg: #7d4e00; --bad: #ffebe9;
  --badfg: #a40e26; --tie: #ddf4ff; --tiefg: #0a3069; }
* { box-sizing: border-box; }
html { -webkit-text-size-adjust: 100%; }
body { margin: 0; color: var(--fg); background: var(--bg); line-height: 1.5;
  font: 16px/1.5 system-ui, -apple-system, "Segoe UI", Roboto, "DejaVu Sans", sans-serif; }
main { max-width: 72rem; margin: 0 auto; padding: 1rem 1.25rem 4rem; }
h1 { font-size: 1.6rem; line-height: 1.25; margin: 0.5rem 0 0.75rem; overflow-wrap: anywhere; }
h2 { font-size: 1.3rem; margin: 2.5rem 0 0.5rem; padding-bottom: 0.25rem;
  border-bottom: 1px solid var(--line); }
h3 { font-size: 1.1rem; margin: 1.75rem 0 0.5rem; }
p { margin: 0.5rem 0; max-width: 48rem; overflow-wrap: anywhere; }
p.muted, .note, figcaption { color: var(--muted); font-size: 0.9rem; }
p.warning { background: var(--warn); color: var(--warnfg); padding: 0.5rem 0.75rem;
  border-radius: 6px; font-weight: 600; }
nav.toc { background: var(--alt); border: 1px solid var(--line); border-radius: 6px;
  padding: 0.5rem 1rem; margin: 1rem 0; font-size: 0.95rem; }
nav.toc ul { margin: 0.25rem 0; padding-left: 1.25rem; }
a { color: #0969da; }
.scroll { overflow-x: auto; -webkit-overflow-scrolling: touch; max-width: 100%;
  margin: 0.5rem 0 1rem; border: 1px solid var(--line); border-radius: 6px; }
table { border-collapse: collapse; font-size: 0.875rem; width: max-content; min-width: 100%; }
caption { text-align: left; padding: 0.4rem 0.6rem; color: var(--muted); caption-side: top; }
th, td { padding: 0.3rem 0.6rem; border-top: 1px solid var(--line); vertical-align: top;
  text-align: left; }
td.wrap { min-width: 14rem; max-width: 32rem; white-space: normal; }
th { background: var(--alt); position: sticky; top: 0; white-space: nowrap; }
tbody tr:nth-child(even) td { background: #fbfcfd; }
td.num { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }
td.dev-ok { background: var(--ok); color: var(--okfg); text-align: right; }
td.dev-warn { background: var(--warn); color: var(--warnfg); text-align: right;
  font-weight: 600; }
td.dev-bad { background: var(--bad); color: var(--badfg); text-align: right; font-weight: 700; }
td.holds, td.fails, td.tie, td.na { font-weight: 700; white-space: nowrap; }
td.holds { background: var(--ok); color: var(--okfg); }
td.fails { background: var(--bad); color: var(--badfg); }
td.tie { background: var(--tie); color: var(--tiefg); }
td.na { color: var(--muted); }
td.stopped { color: var(--badfg); font-weight: 600; }
td.tag { white-space: nowrap; font-family: ui-monospace, "DejaVu Sans Mono", monospace; }
figure { margin: 1rem 0 1.5rem; }
figure svg.plot, figure img { display: block; width: 100%; max-width: 52rem; height: auto;
  background: #fff; }
details { margin: 0.5rem 0 1rem; }
summary { cursor: pointer; color: var(--muted); }
pre { overflow-x: auto; background: var(--alt); border: 1px solid var(--line);
  border-radius: 6px; padding: 0.75rem; font-size: 0.8rem; line-height: 1.35; }
.legend span { display: inline-block; padding: 0 0.4rem; margin: 0 0.25rem 0.25rem 0;
  border-radius: 4px; font-size: 0.85rem; }
@media (max-width: 40rem) {
  body { font-size: 15px; }
  main { padding: 0.75rem 0.75rem 3rem; }
  h1 { font-size: 1.3rem; }
  h2 { font-size: 1.15rem; }
  td.wrap { min-width: 11rem; }
}
@media print { nav.toc { display: none; } .scroll { overflow: visible; } }
"""

#: Columns of a table whose text is long prose (wrapped instead of kept on one line).
_WRAP = {"claim of the paper", "test", "values", "note", "finding", "status"}


def _e(text: object) -> str:
    return escape(str(text), quote=True)


def _table(t: Table) -> str:
    wrap = {i for i, h in enumerate(t.header) if h in _WRAP}
    out = ['<div class="scroll"><table>']
    if t.caption:
        out.append(f"<caption>{_e(t.caption)}</caption>")
    if any(t.header):
        out.append("<thead><tr>" + "".join(f'<th scope="col">{_e(h)}</th>' for h in t.header)
                   + "</tr></thead>")
    out.append("<tbody>")
    for row in t.rows:
        cells = []
        for i, c in enumerate(row):
            cell = c if isinstance(c, Cell) else Cell(str(c))
            cls = " ".join(x for x in (cell.cls, "wrap" if i in wrap else "") if x)
            attr = f' class="{_e(cls)}"' if cls else ""
            cells.append(f"<td{attr}>{_e(cell.text)}</td>")
        out.append("<tr>" + "".join(cells) + "</tr>")
    out.append("</tbody></table></div>")
    if t.note:
        out.append(f'<p class="note">{_e(t.note)}</p>')
    return "".join(out)


def _figure(f: Figure) -> str:
    if f.svg is not None:
        body = f.svg  # matplotlib's SVG: its text is escaped by matplotlib's XML writer
    elif f.png is not None:
        body = f'<img src="{png_data_uri(f.png)}" alt="{_e(f.caption)}">'
    else:
        return ""
    return f'<figure class="fig">{body}<figcaption>{_e(f.caption)}</figcaption></figure>'


def _block(b: Block) -> str:
    if isinstance(b, Table):
        return _table(b)
    if isinstance(b, Figure):
        return _figure(b)
    if isinstance(b, Pre):
        return f"<details><summary>{_e(b.summary)}</summary><pre>{_e(b.text)}</pre></details>"
    if isinstance(b, Text):
        cls = f' class="{_e(b.cls)}"' if b.cls else ""
        return f"<p{cls}>{_e(b.text)}</p>"
    raise TypeError(f"unknown report block {type(b).__name__}")


def _section(s: Section, level: int) -> str:
    h = min(level, 6)
    out = [f'<section id="{_e(s.id)}" data-section="{_e(s.id)}">',
           f"<h{h}>{_e(s.title)}</h{h}>"]
    out += [_block(b) for b in s.blocks]
    out += [_section(c, level + 1) for c in s.children]
    out.append("</section>")
    return "\n".join(out)


def _toc(sections: list[Section]) -> str:
    def items(ss: list[Section]) -> str:
        li = []
        for s in ss:
            sub = f"<ul>{items(s.children)}</ul>" if s.children else ""
            li.append(f'<li><a href="#{_e(s.id)}">{_e(s.title)}</a>{sub}</li>')
        return "".join(li)

    return f'<nav class="toc" aria-label="contents"><ul>{items(sections)}</ul></nav>'


_LEGEND = ('<p class="legend muted">Marks: '
           '<span style="background:var(--ok);color:var(--okfg)">agrees / holds</span>'
           '<span style="background:var(--warn);color:var(--warnfg)">deviates (warning)</span>'
           '<span style="background:var(--bad);color:var(--badfg)">deviates / fails</span>'
           '<span style="background:var(--tie);color:var(--tiefg)">tie</span></p>')


def render(rep: Report) -> str:
    """The report as one HTML document (UTF-8 text)."""
    body = [f"<h1>{_e(rep.title)}</h1>",
            f'<p class="muted">Report of the {_e(rep.kind)} output folder '
            f"<code>{_e(rep.directory)}</code>, written by dynsurf.</p>"]
    body += [_block(t) for t in rep.summary]
    body.append(_LEGEND)
    body.append(_toc(rep.sections))
    body += [_section(s, 2) for s in rep.sections]
    return ("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
            '<meta name="viewport" content="width=device-width, initial-scale=1">\n'
            '<meta name="generator" content="dynsurf">\n'
            "<meta http-equiv=\"Content-Security-Policy\" content=\"default-src 'none'; "
            "img-src data:; style-src 'unsafe-inline'\">\n"
            f"<title>{_e(rep.title)}</title>\n<style>{CSS}</style>\n</head>\n<body>\n<main>\n"
            + "\n".join(body) + "\n</main>\n</body>\n</html>\n")
