"""Read an output folder of ``dynsurf`` and build its :class:`~dynsurf.reports.model.Report`.

:func:`detect` tells the kind of folder from the files there:

=============  ==========================================================================
``reproduce``  ``metrics.csv`` and/or study folders ``STUDY/runs/`` (``dynsurf reproduce``);
               a single study folder (``out/chen2016``) counts as a reproduction of it
``sweep``      ``sweep.json`` (``dynsurf sweep``)
``tune``       ``tune.json`` or ``best.toml`` with ``result.json`` (``dynsurf tune``)
``calibrate``  ``calibrated.toml`` with ``table.json`` (``dynsurf calibrate``)
``run``        ``NAME.json`` with ``NAME.csv`` holding a scenario and a status (``dynsurf run``)
=============  ==========================================================================

Per study of a reproduction the report holds the paper-versus-ours tables (each deviation
marked, :data:`~dynsurf.reports.model.DEV_OK`, :data:`~dynsurf.reports.model.DEV_WARN`), the
claims of the paper with their verdict and the test behind each (``STUDY/claims.json``), the
figures (SVG, :mod:`dynsurf.reports.figures`), the settings and every parameter with its
provenance tag and note, and the study's terminal tables.  Every report ends with its
provenance (:func:`provenance_section`).
"""

from __future__ import annotations

import base64
import csv
import datetime as _dt
import json
import math
import os
import platform
import re
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from dynsurf.reports.model import (
    DEV_OK,
    DEV_WARN,
    Cell,
    Figure,
    Pre,
    Report,
    Section,
    Table,
    Text,
)

#: Kinds of output folder :func:`detect` recognises.
KINDS = ("reproduce", "sweep", "tune", "calibrate", "run")
#: Titles of the studies the package ships.
STUDY_TITLES = {"chen2016": "P1 — Chen, Shi, Nan, Ren (2016): adaptive neural DSC with "
                            "input saturation",
                "liu2016": "P2 — Liu, Wang, Zhang (2016): prescribed performance with "
                           "hysteresis, MIMO"}
#: What an untagged parameter is shown as: a value as written in its scenario file (in the
#: shipped paper scenarios, the paper's own value).
UNTAGGED = "given"
#: Meaning of each provenance tag, for the legend under a parameter table.
TAG_LEGEND = {
    "given": "as written in the scenario file (the shipped paper scenarios: the paper's value)",
    "confirmed": "checked against the paper", "inferred": "not printed; inferred (see note)",
    "unknown": "not in the paper; our choice (see note)", "tuned": "set by dynsurf tune",
    "calibrated": "set by dynsurf calibrate", "override": "changed for this run (--set or "
    "the study's plan; the note says what it replaced)",
}
_METRICS = ("IAE", "ISDE", "IAV", "ISDV")


class ReportError(ValueError):
    """The folder is not an output folder of dynsurf (one line)."""


# ----------------------------------------------------------------------------- detection
def series_path(json_path: Path) -> Path | None:
    """The stored series beside a run's ``NAME.json``: ``NAME.parquet`` or ``NAME.csv``."""
    for suffix in (".parquet", ".csv"):
        p = json_path.with_suffix(suffix)
        if p.is_file():
            return p
    return None


def _is_run_json(path: Path) -> bool:
    if series_path(path) is None:
        return False
    try:
        meta = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return isinstance(meta, dict) and "scenario" in meta and "status" in meta


def _study_dirs(d: Path) -> list[Path]:
    """The study folders of a reproduce output: ``STUDY/runs/`` beside its tables."""
    return sorted(p for p in d.iterdir() if p.is_dir() and (p / "runs").is_dir()
                  and any((p / f).is_file() for f in ("tables.txt", "table.txt",
                                                        "claims.json")))


def detect(directory: str | Path) -> str:
    """The kind of output folder ``directory`` is (one of :data:`KINDS`).

    Raises
    ------
    ReportError
        Not a folder, or none of the known outputs is there.
    """
    d = Path(directory)
    if not d.is_dir():
        raise ReportError(f"{d}: not a folder")
    if (d / "sweep.json").is_file():
        return "sweep"
    if (d / "tune.json").is_file() or ((d / "best.toml").is_file()
                                       and (d / "result.json").is_file()):
        return "tune"
    if (d / "calibrated.toml").is_file() and (d / "table.json").is_file():
        return "calibrate"
    one_study = (d / "runs").is_dir() and any(
        (d / f).is_file() for f in ("tables.txt", "table.txt", "claims.json"))
    if (d / "metrics.csv").is_file() or one_study or _study_dirs(d):
        return "reproduce"
    if any(_is_run_json(p) for p in d.glob("*.json")):
        return "run"
    raise ReportError(f"{d}: not a dynsurf output folder (expected metrics.csv or STUDY/runs/ "
                      "of reproduce, sweep.json of sweep, tune.json of tune, calibrated.toml "
                      "of calibrate, or NAME.json with NAME.csv of run)")


# ----------------------------------------------------------------------------- small helpers
def fmt(v: Any) -> str:
    """A value as report text: 4 significant digits, ``—`` for missing, ``inf`` spelt out."""
    if v is None or v == "":
        return "—"
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "—"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return f"{v:.4g}"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(fmt(x) for x in v) + "]"
    return str(v)


def _num(v: Any) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def deviation_cell(ours: float, paper: float) -> Cell:
    """The relative deviation ``(ours − paper)/paper`` as a marked cell."""
    from dynsurf.studies.chen2016 import rel_dev

    d = rel_dev(ours, None if math.isnan(paper) else paper)
    if math.isnan(d):
        return Cell("—")
    a = abs(d)
    cls = "dev-ok" if a <= DEV_OK else "dev-warn" if a <= DEV_WARN else "dev-bad"
    pct = 100.0 * d
    return Cell(f"{pct:+.1f} %" if abs(pct) < 10 else f"{pct:+.0f} %", cls)


def _verdict(outcome: str) -> Cell:
    return Cell(outcome, {"holds": "holds", "fails": "fails", "tie": "tie"}.get(outcome, "na"))


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as err:
        raise ReportError(f"{path}: unreadable ({type(err).__name__}: {err})") from None


def _read_text(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except OSError:
        return ""


def read_rows(path: Path) -> list[dict[str, str]]:
    """The rows of ``metrics.csv`` (empty when it does not exist)."""
    if not path.is_file():
        return []
    with path.open(encoding="utf-8", newline="") as fh:
        return list(csv.DictReader(fh))


def _read_columns(path: Path, names: Iterable[str] | None) -> tuple[list[str], np.ndarray]:
    """Signal names and ``[t, signals…]`` columns of a stored series (CSV or Parquet)."""
    want = None if names is None else set(names)
    if path.suffix == ".parquet":
        try:
            import pyarrow.parquet as pq
        except ImportError:
            raise ReportError(f"{path}: reading Parquet series needs pyarrow: pip install "
                              "'dynsurf[sweep]'") from None
        header = pq.read_schema(path).names
        keep = [n for n in header[1:] if want is None or n in want]
        table = pq.read_table(path, columns=[header[0], *keep])
        data = np.column_stack([table.column(i).to_numpy() for i in range(table.num_columns)])
        return keep, data
    with path.open(encoding="utf-8") as fh:
        header = fh.readline().strip().split(",")
    cols = [i for i, n in enumerate(header) if i > 0 and (want is None or n in want)]
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2, usecols=[0, *cols])
    return [header[i] for i in cols], data


def read_run(csv_path: Path, meta: Mapping[str, Any] | None = None,
             names: Iterable[str] | None = None) -> Any:
    """A stored run (``NAME.parquet`` or ``NAME.csv`` + ``NAME.json``) as a Result.

    Parameters
    ----------
    csv_path : Path
        The time series (CSV with header row ``t,signal,…``, or Parquet with those columns).
    meta : mapping, optional
        Its JSON (default: read from ``NAME.json`` beside it).
    names : iterable of str, optional
        Read only these signals (those the file has).

    Returns
    -------
    dynsurf.results.result.Result
    """
    from dynsurf.results.result import Result, Status

    if meta is None:
        meta = _read_json(csv_path.with_suffix(".json"))
    cols, data = _read_columns(csv_path, names)
    st = meta.get("status", {}) or {}
    status = Status(code=int(st.get("code", 0)), time=_num(st.get("time")),
                    where=str(st.get("where", "")), value=_num(st.get("value")))
    return Result(t=data[:, 0].copy(), data=data[:, 1:].copy(),
                  names=cols, scenario=dict(meta.get("scenario", {})),
                  settings=dict(meta.get("settings", {})), status=status)


# ----------------------------------------------------------------------------- parameters
def flatten(obj: Any, prefix: str = "") -> dict[str, Any]:
    """Dotted paths of a nested mapping (``controller.k``, ``reference.terms[0].fn``).

    Lists of scalars stay one value; lists of tables are walked with ``[i]``; ``None``
    (an unset optional field) is left out.
    """
    out: dict[str, Any] = {}
    if isinstance(obj, Mapping):
        for k, v in obj.items():
            out.update(flatten(v, f"{prefix}.{k}" if prefix else str(k)))
    elif isinstance(obj, list) and any(isinstance(v, (Mapping, list)) for v in obj):
        for i, v in enumerate(obj):
            out.update(flatten(v, f"{prefix}[{i}]"))
    elif obj is not None:
        out[prefix] = obj
    return out


def _provenance_of(path: str, prov: Mapping[str, Mapping[str, str]]) -> tuple[str, str]:
    """Tag and note of ``path``: its own entry, or the entry of the value holding it."""
    p = path
    while p:
        if p in prov:
            e = prov[p]
            return str(e.get("tag", UNTAGGED)), str(e.get("note", ""))
        cut = max(p.rfind("."), p.rfind("["))
        p = p[:cut] if cut > 0 else ""
    return UNTAGGED, ""


def parameter_table(scenarios: list[Mapping[str, Any]],
                    provenances: list[Mapping[str, Mapping[str, str]]],
                    caption: str, skip: tuple[str, ...] = ("paper", "provenance")) -> Table:
    """Every parameter of one or more runs of a scenario, with its tag and note.

    A parameter that differs between the runs shows each of its values, tagged
    ``varied`` (the study's plan sets it per run).
    """
    flats = [flatten({k: v for k, v in sc.items() if k not in skip}) for sc in scenarios]
    paths: list[str] = []
    for f in flats:
        paths += [p for p in f if p not in paths]
    rows: list[list[Cell | str]] = []
    for p in paths:
        vals = [f.get(p) for f in flats]
        distinct: list[Any] = []
        for v in vals:
            if v not in distinct:
                distinct.append(v)
        if len(distinct) > 1:
            rows.append([p, " | ".join(fmt(v) for v in distinct), Cell("varied", "tag"),
                         f"set per run by the study ({len(scenarios)} runs)"])
            continue
        tag, note = _provenance_of(p, provenances[0] if provenances else {})
        rows.append([p, fmt(distinct[0]), Cell(tag, "tag"), note])
    return Table(["parameter", "value", "tag", "note"], rows, caption=caption)


def tag_legend(tables: Iterable[Table]) -> Text:
    """One line explaining the tags used in ``tables``."""
    used: list[str] = []
    for t in tables:
        for r in t.rows:
            c = r[2]
            tag = c.text if isinstance(c, Cell) else str(c)
            if tag not in used:
                used.append(tag)
    parts = [f"{t}: {TAG_LEGEND[t]}" for t in used if t in TAG_LEGEND]
    if "varied" in used:
        parts.append("varied: differs between the runs (each value listed)")
    return Text("Tags — " + "; ".join(parts) + ".", "muted")


def settings_table(settings: Mapping[str, Any], caption: str) -> Table:
    """The simulation settings of a run (solver, step, engine, …), provenance left out."""
    rows: list[list[Cell | str]] = [[k, fmt(v)] for k, v in settings.items()
                                    if k != "provenance" and not isinstance(v, Mapping)]
    return Table(["setting", "value"], rows, caption=caption)


# ----------------------------------------------------------------------------- provenance
def provenance_section(command: str | None, directory: Path,
                       recorded: Mapping[str, Any] | None = None) -> Section:
    """Who built the report, from what: versions, source hash, date, command line.

    Parameters
    ----------
    command : str, optional
        The command line that produced the outputs and the report.
    directory : Path
        The output folder.
    recorded : mapping, optional
        What the folder's own files record (e.g. the dynsurf version a sweep was run with).
    """
    import matplotlib
    import numba
    import scipy

    from dynsurf import __version__
    from dynsurf._numba_cache import source_hash

    now = _dt.datetime.now(_dt.UTC).replace(microsecond=0).isoformat()
    rows: list[list[Cell | str]] = [
        ["dynsurf version", __version__],
        ["source hash", source_hash()],
        ["date (UTC)", now],
        ["command line", command or "—"],
        ["output folder", str(directory)],
        ["Python", f"{platform.python_version()} ({platform.python_implementation()})"],
        ["numpy", np.__version__], ["numba", numba.__version__], ["scipy", scipy.__version__],
        ["matplotlib", matplotlib.__version__], ["platform", platform.platform()],
    ]
    for k, v in (recorded or {}).items():
        rows.append([f"recorded by the outputs: {k}", fmt(v)])
    return Section("provenance", "Provenance", [Table(["", ""], rows)])


# ----------------------------------------------------------------------------- reproduce
def _case_of(meta: Mapping[str, Any]) -> str:
    sc = meta.get("scenario", {}) or {}
    return str((sc.get("scenario", {}) or {}).get("case", "")) or "run"


def _runs(study_dir: Path) -> list[tuple[Path, dict[str, Any]]]:
    """``(csv, json)`` of every stored run of a study, in file order."""
    out = []
    for js in sorted((study_dir / "runs").glob("*.json")):
        series = series_path(js)
        if series is not None:
            meta = _read_json(js)
            if isinstance(meta, dict) and "scenario" in meta:
                out.append((series, meta))
    return out


def in_plan_order(runs: list[tuple[Path, dict[str, Any]]], rows: list[dict[str, str]]
                  ) -> list[tuple[Path, dict[str, Any]]]:
    """The runs in the order of the study's rows in ``metrics.csv`` (its plan order).

    A run file is named ``CASE_SCHEME_vmaxV`` (P1) or ``SCHEME`` (P2); runs that match no
    row keep their file order, after the others.
    """
    order: dict[str, int] = {}
    for r in rows:
        v = _num(r.get("v_max"))
        keys = [r.get("scheme", "")]
        if not math.isnan(v):
            keys.insert(0, f"{r.get('case', '')}_{r.get('scheme', '')}_vmax{v:g}")
        for k in keys:
            order.setdefault(k, len(order))
    return sorted(runs, key=lambda pm: order.get(pm[0].stem, len(order)))


def _quick(study: str, claims: Mapping[str, Any] | None,
           runs: list[tuple[Path, dict[str, Any]]]) -> bool:
    """True when the study was run in quick (test) mode: shortened horizons."""
    if claims is not None and "quick" in claims:
        return bool(claims["quick"])
    from dynsurf.scenarios.loader import ScenarioError, builtin_names, load

    names = set(builtin_names())
    for _, meta in runs:
        sc = meta.get("scenario", {}) or {}
        name = str((sc.get("scenario", {}) or {}).get("name", ""))
        if name in names:
            try:
                full = load(name).simulation.t_final
            except ScenarioError:
                continue
            if _num((sc.get("simulation", {}) or {}).get("t_final")) < full:
                return True
    return False


def paper_tables(rows: list[dict[str, str]]) -> list[Table]:
    """Per case: every run's metrics beside the paper's (Tables 1–4 of P1), deviations marked.

    Rows without a paper value (our variants, the cases the paper gives no table for) show
    ours only.
    """
    cases: dict[str, list[dict[str, str]]] = {}
    for r in rows:
        cases.setdefault(r.get("case", ""), []).append(r)
    tables = []
    for case, rs in cases.items():
        has_paper = any(r.get(f"paper_{m}") for r in rs for m in _METRICS)
        head = ["scheme", "v_max"]
        for m in _METRICS:
            head += [f"{m} paper", f"{m} ours", f"{m} dev"] if has_paper else [m]
        head.append("status")
        body: list[list[Cell | str]] = []
        for r in rs:
            line: list[Cell | str] = [r.get("scheme", ""), Cell(fmt(_num(r.get("v_max"))),
                                                                 "num")]
            for m in _METRICS:
                ours = _num(r.get(m))
                if has_paper:
                    paper = _num(r.get(f"paper_{m}"))
                    line += [Cell(fmt(paper), "num"), Cell(fmt(ours), "num"),
                             deviation_cell(ours, paper)]
                else:
                    line.append(Cell(fmt(ours), "num"))
            st = r.get("status", "")
            line.append(Cell(st or "—", "" if st.lower() in ("", "ok") else "stopped"))
            body.append(line)
        cap = f"{case}: paper | ours | deviation (ours − paper)/paper" if has_paper else \
            f"{case}: ours (the paper prints no table for this case)"
        note = (f"Deviation marks: within {100 * DEV_OK:g} % agrees, within "
                f"{100 * DEV_WARN:g} % is marked as a warning, beyond as a deviation."
                if has_paper else "")
        tables.append(Table(head, body, caption=cap, note=note))
    return tables


#: Columns of a P2 row shown in the report, with their headers.
_P2_SHOWN = [("scheme", "scheme"), ("subsystem", "j"), ("min_margin", "min margin"),
             ("min_rel_margin", "rel. margin"), ("t_min_margin", "at t [s]"),
             ("t_first_violation", "1st violation [s]"), ("t_end", "t_end [s]"),
             ("max_abs_v", "max|v|"), ("max_abs_u", "max|u|"), ("rms_e_last5", "RMS e"),
             ("guard_steps", "guard steps"), ("status", "status")]


def margin_table(rows: list[dict[str, str]]) -> Table:
    """P2's table: per run and subsystem, the envelope margin and when it was first lost."""
    body: list[list[Cell | str]] = []
    for r in rows:
        line: list[Cell | str] = []
        for key, _ in _P2_SHOWN:
            v = r.get(key, "")
            if key in ("scheme", "subsystem"):
                line.append(v)
            elif key == "status":
                line.append(Cell(v or "—", "" if v.lower() in ("", "ok") else "stopped"))
            elif key in ("min_margin", "min_rel_margin"):
                x = _num(v)
                line.append(Cell(fmt(x), "dev-bad" if x < 0 else "num"))
            elif key == "t_first_violation":
                line.append(Cell(fmt(_num(v)) if v else "none", "dev-bad" if v else "num"))
            else:
                line.append(Cell(fmt(_num(v)), "num"))
        body.append(line)
    return Table([h for _, h in _P2_SHOWN], body,
                 caption="envelope margin = distance of e_j to the nearer prescribed bound "
                         "(negative: outside); RMS e over the last 5 s",
                 note="A negative margin or a first-violation time is marked: the prescribed "
                      "performance was lost there.")


def claims_blocks(claims: Mapping[str, Any]) -> list[Table | Text]:
    """The claims of the paper, each with its verdict, its test and the values behind it."""
    tol = claims.get("tie_tolerance")
    rows: list[list[Cell | str]] = []
    for c in claims.get("claims", []):
        vals = "; ".join(f"{k} = {fmt(v)}" for k, v in (c.get("values") or {}).items())
        rows.append([_verdict(str(c.get("outcome", "n/a"))), str(c.get("id", "")),
                     str(c.get("claim", "")), str(c.get("test", "")), vals,
                     str(c.get("note", ""))])
    n = {k: sum(1 for r in rows if isinstance(r[0], Cell) and r[0].text == k)
         for k in ("holds", "fails", "tie", "n/a")}
    blocks: list[Table | Text] = [
        Text(f"{len(rows)} claims: {n['holds']} hold, {n['fails']} fail, {n['tie']} tie, "
             f"{n['n/a']} not computable"
             + (f" (tie: the compared quantities differ by less than {100 * tol:g} %)"
                if isinstance(tol, (int, float)) else "") + "."),
        Table(["verdict", "id", "claim of the paper", "test", "values", "note"], rows)]
    finds = claims.get("findings", [])
    if finds:
        frows: list[list[Cell | str]] = [
            [str(f.get("id", "")), str(f.get("finding", "")),
             "; ".join(f"{k} = {fmt(v)}" for k, v in (f.get("values") or {}).items())]
            for f in finds]
        blocks.append(Table(["id", "finding", "values"], frows,
                            caption="Findings of the reproduction (not claims of the paper)"))
    return blocks


def _scheme_of(path: Path, case: str) -> tuple[str, float]:
    """``(scheme, v_max)`` from a run file stem ``CASE_SCHEME_vmaxV``."""
    rest = path.stem[len(case) + 1:] if path.stem.startswith(case + "_") else path.stem
    m = re.match(r"(.*)_vmax([-+0-9.eE]+)$", rest)
    return (m.group(1), float(m.group(2))) if m else (rest, math.nan)


#: Figure ids of the i-th study of a reproduce report start at ``i·STUDY_UID_STRIDE + 1``, so
#: each study's figures are numbered alone (and can be drawn in a process of their own)
STUDY_UID_STRIDE = 1000


def study_section(study_dir: Path, rows: list[dict[str, str]], uid: list[int],
                  figures: bool = True, root: Path | None = None,
                  drawn: list[Any] | Exception | None = None) -> Section:
    """Everything about one reproduced study (see the module docstring).

    ``root`` is the folder the report is written for (default: the study's parent); the
    Markdown links figure files relative to it.  ``drawn``: the study's figures, already drawn
    by :func:`draw_study_figures` (or the exception that stopped them); by default they are
    drawn here.
    """
    root = study_dir.parent if root is None else root
    study = study_dir.name
    sec = Section(f"study-{study}", STUDY_TITLES.get(study, study))
    study_rows = [r for r in rows if r.get("study") == study]
    runs = in_plan_order(_runs(study_dir), study_rows)
    claims_path = study_dir / "claims.json"
    claims = _read_json(claims_path) if claims_path.is_file() else None
    n_bad = sum(1 for _, m in runs if int((m.get("status") or {}).get("code", 0)) != 0)
    if _quick(study, claims, runs):
        sec.blocks.append(Text("QUICK MODE: horizons were shortened for a test; the numbers "
                               "below are not meaningful.", "warning"))
    sec.blocks.append(Text(f"{len(runs)} runs stored in {study}/runs/"
                           + (f", {n_bad} stopped early (marked)" if n_bad else "") + "."))
    tab = Section(f"{study}-tables", "Paper versus ours")
    if any("subsystem" in r and r.get("subsystem") for r in study_rows):
        tab.blocks.append(margin_table(study_rows))
    elif study_rows:
        tab.blocks += paper_tables(study_rows)
    else:
        tab.blocks.append(Text("No rows of this study in metrics.csv.", "muted"))
    sec.children.append(tab)
    cl = Section(f"{study}-claims", "Claims of the paper")
    if claims is not None:
        cl.blocks += claims_blocks(claims)
    else:
        cl.blocks.append(Text(f"This study writes no claims file ({study}/claims.json): its "
                              "claims are not checked numerically yet; the table above is "
                              "what it reproduces.", "muted"))
    sec.children.append(cl)
    if figures:
        from dynsurf.reports import study_figures

        figs = Section(f"{study}-figures", "Figures")
        try:
            if drawn is None:
                drawn = study_figures.figures(study, runs, uid)
            elif isinstance(drawn, Exception):
                raise drawn
            for f in drawn:  # the Markdown links the study's own file, where there is one
                own = study_dir.parent / f.file if f.file else None
                f.file = (os.path.relpath(own, root).replace(os.sep, "/")
                          if own is not None and own.is_file() else None)
            figs.blocks += drawn
        except Exception as err:  # noqa: BLE001 - a figure must not cost the whole report
            figs.blocks.append(Text(f"figures could not be drawn: {type(err).__name__}: "
                                    f"{err}", "warning"))
        pngs = sorted((study_dir / "figures").glob("*.png"))
        if pngs:
            figs.blocks.append(Text(f"The study's own figures ({len(pngs)} PNG files, full "
                                    f"resolution) are in {study}/figures/.", "muted"))
        sec.children.append(figs)
    sec.children.append(_study_parameters(study, runs))
    text = _read_text(study_dir / "tables.txt") or _read_text(study_dir / "table.txt")
    if text:
        sec.children.append(Section(f"{study}-terminal", "Terminal output",
                                    [Pre("tables as printed by dynsurf reproduce", text)]))
    return sec


def _study_parameters(study: str, runs: list[tuple[Path, dict[str, Any]]]) -> Section:
    sec = Section(f"{study}-parameters", "Settings and parameters")
    by_case: dict[str, list[tuple[Path, dict[str, Any]]]] = {}
    for p, m in runs:
        by_case.setdefault(_case_of(m), []).append((p, m))
    tables = []
    for case, rs in by_case.items():
        first = rs[0][1]
        desc = ((first.get("scenario") or {}).get("scenario") or {}).get("description", "")
        sec.blocks.append(settings_table(first.get("settings", {}),
                                         f"{case}: simulation settings (first run, "
                                         f"{rs[0][0].name})"))
        t = parameter_table([m.get("scenario", {}) for _, m in rs],
                            [(m.get("settings") or {}).get("provenance", {}) for _, m in rs],
                            f"{case}: every parameter ({len(rs)} runs) — {desc}")
        tables.append(t)
        sec.blocks.append(t)
    if tables:
        sec.blocks.append(tag_legend(tables))
    runs_rows: list[list[Cell | str]] = []
    for p, m in runs:
        st = m.get("status") or {}
        ok = int(st.get("code", 0)) == 0
        wall = _num((m.get("settings") or {}).get("wall_time_s"))
        runs_rows.append([f"{study}/runs/{p.name}", _case_of(m),
                          Cell(str(st.get("message", "")), "" if ok else "stopped"),
                          Cell(fmt(wall), "num")])
    if runs_rows:
        sec.blocks.append(Table(["run file", "case", "status", "wall [s]"], runs_rows,
                                caption="stored runs"))
    return sec


def reproduce_report(d: Path, command: str | None, figures: bool = True) -> Report:
    """The report of a ``dynsurf reproduce`` output folder (or of one study's folder)."""
    rows = read_rows(d / "metrics.csv")
    studies = _study_dirs(d)
    if not studies and (d / "runs").is_dir():  # a single study's folder
        studies = [d]
        rows = rows or read_rows(d.parent / "metrics.csv")
    rep = Report("dynsurf reproduce: " + ", ".join(s.name for s in studies), "reproduce",
                 str(d))
    drawn: list[list[Any] | Exception | None] = [None] * len(studies)
    if figures and len(studies) > 1:
        drawn = list(_draw_in_parallel(studies, rows))
    for i, s in enumerate(studies):
        rep.sections.append(study_section(s, rows, [i * STUDY_UID_STRIDE], figures, root=d,
                                          drawn=drawn[i]))
    rep.sections.append(provenance_section(command, d))
    return rep


def draw_study_figures(study_dir: Path, rows: list[dict[str, str]], index: int,
                       ) -> list[Any] | Exception:
    """The figures of the ``index``-th study of a report (ids from its own uid range), or the
    exception that stopped them; what :func:`study_section` draws itself without ``drawn``."""
    from dynsurf.reports import study_figures

    study = study_dir.name
    runs = in_plan_order(_runs(study_dir), [r for r in rows if r.get("study") == study])
    try:
        return study_figures.figures(study, runs, [index * STUDY_UID_STRIDE])
    except Exception as err:  # noqa: BLE001 - reported in the section, as when drawn there
        return err


def _draw_in_parallel(studies: list[Path], rows: list[dict[str, str]],
                      ) -> list[list[Any] | Exception | None]:
    """Each study's figures in a forked process of its own (matplotlib is the report's main
    cost); ``None`` for a study to be drawn in this process (no fork here, or a failed worker).
    The figures are the same bytes either way: each study numbers its own ids."""
    import concurrent.futures as cf
    import multiprocessing as mp

    from dynsurf.studies.common import can_fork

    out: list[list[Any] | Exception | None] = [None] * len(studies)
    if not can_fork():
        return out
    try:
        with cf.ProcessPoolExecutor(max_workers=min(len(studies), os.cpu_count() or 1),
                                    mp_context=mp.get_context("fork")) as pool:
            futs = [pool.submit(draw_study_figures, s, rows, i) for i, s in enumerate(studies)]
            for i, fut in enumerate(futs):
                try:
                    out[i] = fut.result()
                except Exception:  # noqa: BLE001 - a worker that died: draw it here instead
                    out[i] = None
    except (OSError, RuntimeError):  # no processes to be had: draw everything here
        return [None] * len(studies)
    return out


# ----------------------------------------------------------------------------- run
def run_report(d: Path, command: str | None, figures: bool = True) -> Report:
    """The report of a ``dynsurf run --out`` folder: one section per stored run."""
    metas = [(p, _read_json(p)) for p in sorted(d.glob("*.json")) if _is_run_json(p)]
    rep = Report("dynsurf run: " + ", ".join(p.stem for p, _ in metas), "run", str(d))
    uid = [0]
    for p, meta in metas:
        sc = meta.get("scenario", {}) or {}
        name = str((sc.get("scenario") or {}).get("name", p.stem))
        sec = Section(f"run-{p.stem}", f"Run {p.stem}: {name}")
        st = meta.get("status") or {}
        ok = int(st.get("code", 0)) == 0
        desc = (sc.get("scenario") or {}).get("description", "")
        if desc:
            sec.blocks.append(Text(str(desc)))
        sec.blocks.append(Text(f"status: {st.get('message', '?')}", "" if ok else "warning"))
        met = meta.get("metrics") or {}
        if met and all(isinstance(v, Mapping) for v in met.values()):
            names = list(next(iter(met.values())).keys())
            mrows: list[list[Cell | str]] = [[k, *[Cell(fmt(v.get(n)), "num") for n in names]]
                                             for k, v in met.items()]
            sec.blocks.append(Table(["loop", *names], mrows, caption="metrics"))
        elif met:
            sec.blocks.append(Table(["metric", "value"],
                                    [[k, Cell(fmt(v), "num")] for k, v in met.items()],
                                    caption="metrics"))
        if figures:
            from dynsurf.reports import study_figures

            try:
                sec.blocks += study_figures.run_figures(series_path(p) or p.with_suffix(".csv"),
                                                         meta, uid)
            except Exception as err:  # noqa: BLE001 - a figure must not cost the report
                sec.blocks.append(Text(f"figure could not be drawn: {type(err).__name__}: "
                                       f"{err}", "warning"))
        settings = meta.get("settings", {}) or {}
        sec.blocks.append(settings_table(settings, "simulation settings"))
        t = parameter_table([sc], [settings.get("provenance", {})], "every parameter")
        sec.blocks += [t, tag_legend([t])]
        rep.sections.append(sec)
    rep.sections.append(provenance_section(command, d))
    return rep


# ----------------------------------------------------------------------------- sweep, tune
def png_figures(d: Path, names: Iterable[str], rel: str = "") -> list[Figure]:
    """Embed PNG figures an output folder holds (those of sweep summaries and tuning)."""
    out = []
    for p in names:
        f = d / p
        if f.is_file():
            out.append(Figure(caption=f"{rel}{p}", png=f.read_bytes(), file=f"{rel}{p}"))
    return out


def _toml_parameters(path: Path, caption: str) -> list[Table | Text]:
    """The parameters of a scenario file with their tags (``best.toml``, ``calibrated.toml``)."""
    from dynsurf.scenarios.loader import ScenarioError, load, scenario_dict

    try:
        sc = load(path)
    except (ScenarioError, OSError) as err:
        return [Text(f"{path.name}: cannot be loaded ({err})", "warning")]
    t = parameter_table([scenario_dict(sc)], [sc.provenance], caption)
    return [t, tag_legend([t])]


def sweep_report(d: Path, command: str | None, figures: bool = True) -> Report:
    """The report of a ``dynsurf sweep`` results folder: manifest, summary, figures."""
    man = _read_json(d / "sweep.json")
    rep = Report(f"dynsurf sweep: {man.get('name', d.name)}", "sweep", str(d))
    sec = Section("sweep", f"Sweep {man.get('name', '')}")
    keep = ("name", "mode", "base", "n_runs", "n_chunks", "chunk_size", "grid_paths",
            "param_paths", "metrics", "signals", "series", "plan_hash", "created")
    sec.blocks.append(Table(["", ""], [[k, fmt(man.get(k))] for k in keep if k in man],
                            caption="manifest (sweep.json)"))
    summ = Section("sweep-summary", "Summary")
    try:
        from dynsurf.sweeps.summary import summarize

        s = summarize(d, plots=figures)
        summ.blocks.append(Pre("summary tables (ok runs)", s.text))
        for line in s.skipped:
            summ.blocks.append(Text(line, "warning"))
        if figures:
            summ.blocks += png_figures(d, sorted(f.relative_to(d).as_posix()
                                                 for f in s.files))
    except Exception as err:  # noqa: BLE001 - e.g. pyarrow missing, no chunk finished
        summ.blocks.append(Text(f"no summary: {err}", "warning"))
    sec.children.append(summ)
    spec = _read_text(d / "spec.toml")
    if spec:
        sec.children.append(Section("sweep-spec", "Sweep file", [Pre("spec.toml", spec)]))
    rep.sections.append(sec)
    rep.sections.append(provenance_section(command, d, {
        "dynsurf version": man.get("dynsurf_version"), "created": man.get("created")}))
    return rep


def tune_report(d: Path, command: str | None, figures: bool = True,
                kind: str = "tune") -> Report:
    """The report of a ``dynsurf tune`` (or ``calibrate``) output folder."""
    res = _read_json(d / "result.json") if (d / "result.json").is_file() else {}
    name = res.get("name") or d.name
    rep = Report(f"dynsurf {kind}: {name}", kind, str(d))
    sec = Section(kind, f"{kind.capitalize()} {name}")
    rows: list[list[Cell | str]] = []
    for k in ("feasible", "objective_text", "objective", "violation", "evaluations",
              "runs_simulated", "runs_replayed", "wall_s"):
        if k in res:
            rows.append([k, fmt(res[k])])
    if rows:
        sec.blocks.append(Table(["", ""], rows, caption="result (result.json)"))
    vals = res.get("values") or {}
    start = res.get("start") or {}
    if vals:
        sec.blocks.append(Table(["parameter", "start", kind + "d" if kind == "tune"
                                 else "calibrated"],
                                [[p, Cell(fmt(start.get(p)), "num"), Cell(fmt(v), "num")]
                                 for p, v in vals.items()], caption="values found"))
    for txt in ("validation.txt", "table.txt"):
        t = _read_text(d / txt)
        if t:
            sec.blocks.append(Pre(txt, t))
    if figures:
        pngs = sorted(p.name for p in d.glob("*.png"))
        if pngs:
            sec.children.append(Section(f"{kind}-figures", "Figures", [*png_figures(d, pngs)]))
    toml = d / ("best.toml" if kind == "tune" else "calibrated.toml")
    if toml.is_file():
        sec.children.append(Section(f"{kind}-parameters", "Parameters",
                                    [*_toml_parameters(toml, f"every parameter of "
                                                             f"{toml.name}")]))
    spec = _read_text(d / "spec.toml")
    if spec:
        sec.children.append(Section(f"{kind}-spec", "Spec file", [Pre("spec.toml", spec)]))
    rep.sections.append(sec)
    rep.sections.append(provenance_section(command, d, {"dynsurf version": res.get("dynsurf")}))
    return rep


# ----------------------------------------------------------------------------- entry point
def build(directory: str | Path, command: str | None = None, *, figures: bool = True
          ) -> Report:
    """The report of an output folder of any kind (:func:`detect`).

    Parameters
    ----------
    directory : str or Path
        An output folder of ``dynsurf reproduce``, ``run``, ``sweep``, ``tune`` or
        ``calibrate``.
    command : str, optional
        The command line to record in the provenance.
    figures : bool
        Draw the figures (off: tables and text only, much faster).

    Raises
    ------
    ReportError
        Not an output folder, or a file of it that cannot be read (one line).
    """
    d = Path(directory)
    kind = detect(d)
    if kind == "reproduce":
        return reproduce_report(d, command, figures)
    if kind == "run":
        return run_report(d, command, figures)
    if kind == "sweep":
        return sweep_report(d, command, figures)
    if kind == "calibrate":
        return tune_report(d, command, figures, kind="calibrate")
    return tune_report(d, command, figures)


def png_data_uri(data: bytes) -> str:
    """A ``data:image/png;base64,…`` URI of PNG bytes."""
    return "data:image/png;base64," + base64.b64encode(data).decode("ascii")
