"""Fill the numbers in the docs from the stored outputs they come from (issue 15).

A figure in a markdown file is written between two markers naming where it comes from::

    <!-- num:bench:B1.lines.dynsurf.median_s;ms;.2f -->1.89<!-- /num -->

The marker is ``num:SOURCE:EXPR;OP;OP…`` (no ``|``: it would split a markdown table cell):

* ``SOURCE`` is a stored JSON file named in :data:`SOURCES` (``bench``: benchmarks/results.json;
  ``pin1``/``pin2``: the pinned P1/P2 study results; ``repro``: docs/data/reproduction.json,
  written by ``scripts/reproduction_numbers.py`` from the studies' runs; ``mutation``:
  docs/data/mutation.json, written by ``scripts/mutation.py --json``).
* ``EXPR`` is a dotted path into it (``B1.lines.dynsurf.median_s``; a key that itself holds
  dots, such as ``0.002``, is matched whole, the longest key first; an integer indexes a
  list; a ``|`` in a source's key is written ``/``, as in ``runs.smd-case1/S1/v_max=14.0``),
  or two paths separated by `` / `` (with spaces): their ratio.
* ``OP`` is applied left to right: ``ms``/``us``/``ns``/``pct`` scale by 1e3/1e6/1e9/100,
  ``mul:X``/``div:X`` by ``X``;
  ``abs``, ``min``, ``max``, ``first``, ``last`` (of a list); a Python format spec
  (``.2f``, ``.3g``, ``,.0f``: a thousands separator is written as a thin space); ``e2``
  writes ``1.05e-7``; ``p2`` writes ``1.05·10⁻⁷`` (2 = significant digits after the first);
  ``date`` keeps the date part of ``YYYY-MM-DD hh:mm:ss``; ``load`` writes a
  ``[1-min, 5-min, 15-min]`` load average as ``0.96``; ``le:X`` / ``ge:X`` write ``met`` when
  the value is at most / at least the target ``X``, else ``missed by N %``; ``or:TEXT``
  writes ``TEXT`` for a missing value (JSON ``null``); ``join`` writes a list as ``a; b`` (an
  empty list counts as missing). A string value is written as is, and
  once a value has been formatted the operations after it are not applied.

Run ``python scripts/docs_numbers.py`` to rewrite every marked figure in :data:`FILES` from
its source (prints what changed); ``--check`` only reports differences and missing keys and
exits 1 if there are any (``tests/test_docs_numbers.py`` does the same in the default suite).
New keys in a source never break anything; a marker whose key is gone is reported by name.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]

#: source name -> stored JSON file (relative to the repository root)
SOURCES: dict[str, str] = {
    "bench": "benchmarks/results.json",
    "pin1": "tests/data/pinned/chen2016.json",
    "pin2": "tests/data/pinned/liu2016.json",
    "repro": "docs/data/reproduction.json",
    "mutation": "docs/data/mutation.json",
}

#: markdown files whose marked figures are generated
FILES: tuple[str, ...] = ("README.md", "docs/performance.md", "docs/reproduction.md",
                          "docs/testing.md")

COMMAND = "python scripts/docs_numbers.py"

MARK = re.compile(r"<!-- num:(?P<key>[^>]*?) -->(?P<text>.*?)<!-- /num -->", re.S)

_SUP = str.maketrans("0123456789-", "⁰¹²³⁴⁵⁶⁷⁸⁹⁻")


class DocsNumberError(ValueError):
    """A marker that cannot be evaluated (unknown source, missing key, bad operation)."""


def _load(source: str, cache: dict[str, Any]) -> Any:
    if source not in SOURCES:
        raise DocsNumberError(f"unknown source {source!r} (known: {', '.join(SOURCES)})")
    if source not in cache:
        path = ROOT / SOURCES[source]
        if not path.is_file():
            raise DocsNumberError(f"source file {SOURCES[source]} does not exist")
        cache[source] = json.loads(path.read_text(encoding="utf-8"))
    return cache[source]


def lookup(data: Any, path: str) -> Any:
    """Follow a dotted ``path`` into ``data``; keys holding dots are matched whole (longest)."""
    parts = path.split(".")
    node = data
    i = 0
    while i < len(parts):
        if isinstance(node, list):
            try:
                node = node[int(parts[i])]
            except (ValueError, IndexError):
                raise DocsNumberError(f"no list index {parts[i]!r} in {path!r}") from None
            i += 1
            continue
        if not isinstance(node, dict):
            raise DocsNumberError(f"{'.'.join(parts[:i])!r} is a value, not a table, in {path!r}")
        keys = {str(k).replace("|", "/"): k for k in node}
        for j in range(len(parts), i, -1):
            key = ".".join(parts[i:j])
            if key in keys:
                node = node[keys[key]]
                i = j
                break
        else:
            raise DocsNumberError(f"no key {parts[i]!r} at {'.'.join(parts[:i]) or 'top'!r} "
                                  f"(path {path!r})")
    return node


def _pow10(v: float, digits: int) -> str:
    m, e = f"{v:.{digits}e}".split("e")
    e = int(e)
    return m if e == 0 else f"{m}·10{str(e).translate(_SUP)}"


def apply_op(v: Any, op: str) -> Any:
    """Apply one operation of a marker to the value ``v``."""
    scale = {"ms": 1e3, "us": 1e6, "ns": 1e9, "pct": 100.0}
    if op in scale:
        return float(v) * scale[op]
    if op == "abs":
        return abs(float(v))
    if op in ("min", "max", "first", "last"):
        if not isinstance(v, list) or not v:
            raise DocsNumberError(f"{op!r} needs a non-empty list")
        return {"min": min, "max": max, "first": lambda a: a[0], "last": lambda a: a[-1]}[op](v)
    if op == "date":
        return str(v).split(" ")[0]
    if op == "load":
        return f"{float(v[0] if isinstance(v, list) else v):.2f}"
    m = re.fullmatch(r"(mul|div):([0-9.eE+-]+)", op)
    if m:
        return float(v) * float(m.group(2)) if m.group(1) == "mul" else float(v) / float(m.group(2))
    m = re.fullmatch(r"(le|ge):([0-9.eE+-]+)", op)
    if m:
        x, target = float(v), float(m.group(2))
        ok = x <= target if m.group(1) == "le" else x >= target
        if ok:
            return "met"
        miss = x / target - 1.0 if m.group(1) == "le" else 1.0 - x / target
        return f"missed by {100.0 * miss:.0f} %"
    if re.fullmatch(r"e\d", op):
        m, e = f"{float(v):.{op[1]}e}".split("e")
        return f"{m}e{int(e)}"
    if re.fullmatch(r"p\d", op):
        return _pow10(float(v), int(op[1]))
    if re.fullmatch(r"[#,]?\.\d+[fgde%]|,?\d*[fgd]", op):
        s = format(float(v) if "d" not in op else int(v), op)
        return s.replace(",", "\u2009")
    raise DocsNumberError(f"unknown operation {op!r}")


def evaluate(key: str, cache: dict[str, Any] | None = None) -> str:
    """The text a marker ``key`` (``SOURCE:EXPR;OP…``) stands for."""
    cache = {} if cache is None else cache
    source, sep, rest = key.partition(":")
    if not sep:
        raise DocsNumberError(f"marker {key!r} has no 'SOURCE:' prefix")
    expr, *ops = rest.split(";")
    data = _load(source.strip(), cache)
    done = False
    if " / " in expr:
        a, b = (lookup(data, x.strip()) for x in expr.split(" / ", 1))
        v: Any = float(a) / float(b)
    else:
        v = lookup(data, expr.strip())
    for op in (o.strip() for o in ops):
        if op.startswith("or:"):  # the text for a missing value (JSON null)
            v = op[3:] if v is None else v
        elif op == "join":  # a list as "a; b"; an empty list counts as missing
            v = "; ".join(str(x) for x in v) if v else None
        elif v is not None and not (isinstance(v, str) and done):
            v = apply_op(v, op)
        done = isinstance(v, str)
    if isinstance(v, float):
        v = format(v, ".4g")
    return str(v)


@dataclass
class Finding:
    """One marker whose text differs from its source, or that cannot be evaluated."""

    file: str
    line: int
    key: str
    text: str
    expected: str | None
    error: str | None = None

    def __str__(self) -> str:
        where = f"{self.file}:{self.line}: num:{self.key}"
        src = SOURCES.get(self.key.partition(":")[0], "?")
        if self.error:
            return f"{where}: {self.error} (fix the marker, or the source {src})"
        return (f"{where} reads {self.text!r} but {src} gives {self.expected!r}; "
                f"run `{COMMAND}` to rewrite it")


def process(text: str, file: str, cache: dict[str, Any]) -> tuple[str, list[Finding]]:
    """Return ``text`` with every marked figure regenerated, and the findings."""
    findings: list[Finding] = []

    def sub(m: re.Match[str]) -> str:
        key, old = m.group("key"), m.group("text")
        line = text.count("\n", 0, m.start()) + 1
        try:
            new = evaluate(key, cache)
        except DocsNumberError as exc:
            findings.append(Finding(file, line, key, old, None, str(exc)))
            return m.group(0)
        if new != old:
            findings.append(Finding(file, line, key, old, new))
        return f"<!-- num:{key} -->{new}<!-- /num -->"

    return MARK.sub(sub, text), findings


def run(files: tuple[str, ...] = FILES, write: bool = False) -> list[Finding]:
    """Check (and with ``write``, rewrite) the marked figures of ``files``."""
    cache: dict[str, Any] = {}
    found: list[Finding] = []
    for rel in files:
        path = ROOT / rel
        if not path.is_file():
            continue
        text = path.read_text(encoding="utf-8")
        new, f = process(text, rel, cache)
        found += f
        if write and new != text:
            path.write_text(new, encoding="utf-8")
    return found


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="report differences, write nothing")
    ap.add_argument("files", nargs="*", help=f"markdown files (default: {' '.join(FILES)})")
    a = ap.parse_args()
    files = tuple(a.files) if a.files else FILES
    found = run(files, write=not a.check)
    for f in found:
        if f.error or a.check:
            print(f)
        else:
            print(f"{f.file}:{f.line}: num:{f.key}: {f.text!r} -> {f.expected!r}")
    errors = [f for f in found if f.error]
    if a.check:
        return 1 if found else 0
    return 1 if errors else 0


if __name__ == "__main__":
    sys.exit(main())
