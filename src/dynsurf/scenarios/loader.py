"""Loading, overriding and listing scenarios.

Errors are :class:`ScenarioError`, one line each: ``FILE: field a.b[2]: what is allowed``.
"""

from __future__ import annotations

import copy
import difflib
import re
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any, get_args

from pydantic import BaseModel, ValidationError

from dynsurf.scenarios.schema import Scenario

TAGS = ("confirmed", "inferred", "unknown", "tuned", "calibrated")
_PROV_KEYS = {"value", "tag", "note"}


class ScenarioError(ValueError):
    """A scenario file or override is invalid; the message is one line."""


def _data_root() -> Path:
    return Path(str(resources.files("dynsurf.scenarios") / "data"))


def builtin_names() -> list[str]:
    """Names of the scenarios shipped with dynsurf (``study/case``)."""
    root = _data_root()
    return sorted(str(p.relative_to(root).with_suffix("")) for p in root.rglob("*.toml"))


def _strip_provenance(obj: Any, path: str, prov: dict[str, dict[str, str]], src: str) -> Any:
    if isinstance(obj, dict):
        if "value" in obj and set(obj) <= _PROV_KEYS:
            tag = obj.get("tag", "confirmed")
            if tag not in TAGS:
                raise ScenarioError(f"{src}: field {path}: tag must be one of {TAGS} "
                                    f"(got {tag!r}){suggest(tag, TAGS)}")
            prov[path] = {"tag": tag, "note": str(obj.get("note", ""))}
            return obj["value"]
        return {k: _strip_provenance(v, f"{path}.{k}" if path else k, prov, src)
                for k, v in obj.items()}
    if isinstance(obj, list):
        return [_strip_provenance(v, f"{path}[{i}]", prov, src) for i, v in enumerate(obj)]
    return obj


def _loc(loc: tuple[Any, ...]) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        elif part in {"expr", "sinusoids", "step", "piecewise_linear", "chen2016_trapezoid",
                      "saturation", "smooth_saturation", "none", "backlash_hysteresis",
                      "dead_zone", "rate_limit", "lag", "chen2016", "liu2016", "python",
                      "block", "chain", "float", "int", "str", "bool"} or str(part).startswith(
                          ("function-", "list[", "dict[", "tagged-union[", "constrained-")):
            continue  # discriminator tags pydantic adds to the location
        else:
            out += f".{part}" if out else str(part)
    return out or "(top level)"


def _quoted(text: str) -> list[str]:
    return re.findall(r"'([^']*)'", text)


def _models_in(ann: Any) -> list[type[BaseModel]]:
    """The pydantic models inside a type annotation (through unions, lists, ``Annotated``)."""
    out: list[type[BaseModel]] = []
    stack = [ann]
    while stack:
        a = stack.pop(0)
        if isinstance(a, type) and issubclass(a, BaseModel):
            if a not in out:
                out.append(a)
        elif not isinstance(a, str):
            stack.extend(get_args(a))
    return out


def _fields(model: type[BaseModel]) -> dict[str, Any]:
    """A model's fields by the key a file uses (the alias where there is one)."""
    return {info.alias or name: info for name, info in model.model_fields.items()}


def allowed_keys(loc: tuple[Any, ...], root: type[BaseModel] = Scenario) -> list[str] | None:
    """The keys a scenario table at pydantic location ``loc`` may hold (``None``: any key).

    Parameters
    ----------
    loc : tuple
        A pydantic error location without its last element, e.g. ``("controller",
        "chen2016")``; the discriminator tags pydantic adds (``"saturation"``, ``"block"``, …)
        narrow a union to its member, list indices are skipped.
    root : type of BaseModel
        The model ``loc`` starts from.

    Returns
    -------
    list of str or None
        The keys in schema order (aliases where there are any), or ``None`` for a free
        mapping such as ``plant.params``.
    """
    cands: list[type[BaseModel]] = [root]
    for part in loc:
        if isinstance(part, int):
            continue
        hit = [_fields(m)[part] for m in cands if part in _fields(m)]
        if hit:
            cands = [sub for info in hit for sub in _models_in(info.annotation)]
            if not cands:
                return None  # a free mapping such as plant.params
            continue
        tagged = [m for m in cands if "type" in m.model_fields
                  and part in get_args(m.model_fields["type"].annotation)]
        if tagged:
            cands = tagged
    keys: list[str] = []
    for m in cands:
        keys += [k for k in _fields(m) if k not in keys and k != "provenance"]
    return keys


def suggest(word: str, allowed: list[str] | tuple[str, ...]) -> str:
    """`` (did you mean 'x'?)`` for the closest allowed word, or ``""`` if none is close.

    Parameters
    ----------
    word : str
        What was written (a key, a path element, a choice).
    allowed : sequence of str
        What may be written there.

    Returns
    -------
    str
        The hint with a leading space, ready to append to a message.
    """
    close = difflib.get_close_matches(str(word), [str(a) for a in allowed], n=1, cutoff=0.6)
    if not close:
        lower = {str(a).lower(): str(a) for a in allowed}
        close = [lower[str(word).lower()]] if str(word).lower() in lower else []
    return f" (did you mean {close[0]!r}?)" if close else ""


def _one_error(e: Any) -> tuple[str, str]:
    """``(dotted field, what is wrong and allowed)`` of one pydantic error."""
    loc = tuple(e["loc"])
    field = _loc(loc)
    kind = e["type"]
    ctx = e.get("ctx") or {}
    if kind == "missing":
        msg = "missing required key"
    elif kind == "extra_forbidden":
        keys = allowed_keys(loc[:-1]) or []
        hint = suggest(loc[-1], keys).strip(" ()")
        msg = "unknown key" + (f" ({hint + ' ' if hint else ''}allowed: {', '.join(keys)})"
                               if keys else "")
    else:
        msg = e["msg"].removeprefix("Value error, ")
        if "input" in e and kind not in ("model_type",) and not isinstance(e["input"], dict):
            msg += f" (got {e['input']!r})"
        if kind == "literal_error":
            msg += suggest(e.get("input", ""), _quoted(str(ctx.get("expected", ""))))
        elif kind == "union_tag_invalid":
            msg += suggest(ctx.get("tag", ""), _quoted(str(ctx.get("expected_tags", ""))))
    # a model-level check names its own field: "plant.z[1]: …", "actuator.v_max must be …"
    lead = (re.match(r"([A-Za-z_]\w*(?:\.\w+|\[\d+\])*(?: \([^)]*\))?): (.*)$", msg)
            or re.match(r"([A-Za-z_]\w*(?:\.\w+|\[\d+\])+) (.*)$", msg))
    if lead and (field == "(top level)" or lead.group(1).startswith(field)):
        field, msg = lead.group(1), lead.group(2)
    return field, msg


def validation_errors(err: ValidationError) -> list[tuple[str, str]]:
    """Every distinct failure of a validation, as ``(dotted field, message)`` pairs.

    One entry per field: of the alternatives of a union (``v_max`` given as a number or a
    list) only the first is kept, and an error on a field is dropped where one of its own
    elements or keys has a more specific error.

    Parameters
    ----------
    err : pydantic.ValidationError
        The failure of a scenario (or part of one) to validate.

    Returns
    -------
    list of (str, str)
        In the order pydantic reports them (file order).
    """
    found: dict[str, str] = {}
    for e in err.errors(include_url=False):
        field, msg = _one_error(e)
        found.setdefault(field, msg)
    return [(f, m) for f, m in found.items()
            if not any(o != f and o.startswith((f"{f}.", f"{f}[")) for o in found)]


def format_validation_error(err: ValidationError, src: str) -> str:
    """One line naming the file and every failing field with what is allowed.

    A single failure reads ``FILE: field a.b[2]: what is allowed``; several read
    ``FILE: N errors: field a: …; field b: …`` (all of them, in file order).

    Parameters
    ----------
    err : pydantic.ValidationError
        The failure.
    src : str
        What was validated (a file name, ``override``), the message's first word.

    Returns
    -------
    str
        The message of the :class:`ScenarioError`.
    """
    errs = validation_errors(err)
    if len(errs) == 1:
        return f"{src}: field {errs[0][0]}: {errs[0][1]}"
    return f"{src}: {len(errs)} errors: " + "; ".join(f"field {f}: {m}" for f, m in errs)


def from_dict(data: dict[str, Any], src: str = "<dict>") -> Scenario:
    """Validate a raw scenario mapping (provenance tables allowed)."""
    prov: dict[str, dict[str, str]] = {}
    clean = _strip_provenance(copy.deepcopy(data), "", prov, src)
    if "provenance" in clean:
        raise ScenarioError(f"{src}: field provenance: reserved key, use value/tag/note tables")
    clean["provenance"] = prov
    try:
        return Scenario.model_validate(clean)
    except ValidationError as err:
        raise ScenarioError(format_validation_error(err, src)) from None


def resolve(name_or_path: str | Path) -> Path:
    """Map a built-in name (``chen2016/smd-case1``) or a path to an existing TOML file.

    Raises
    ------
    ScenarioError
        For an empty name, a folder, something that is not a regular file (a FIFO would
        block), or a name that is neither a file nor a built-in.
    """
    if not isinstance(name_or_path, (str, Path)):
        raise ScenarioError(f"scenario: expected a built-in name or a path to a TOML file "
                            f"(got {type(name_or_path).__name__} {name_or_path!r})")
    if str(name_or_path).strip() in ("", "."):
        raise ScenarioError(f"{name_or_path!r}: empty scenario name (give a built-in name, "
                            "see `dynsurf list`, or a path to a TOML file)")
    p = Path(name_or_path)
    cand = _data_root() / f"{name_or_path}.toml"
    for path in (p, cand):
        if path.exists() and (path.suffix == ".toml" or path is cand or not cand.exists()):
            if path.is_dir():
                raise ScenarioError(f"{name_or_path}: is a folder, not a scenario file")
            if not path.is_file():
                raise ScenarioError(f"{name_or_path}: not a regular file (a FIFO or device "
                                    "cannot be a scenario)")
            return path
    raise ScenarioError(f"{name_or_path}: no such file or built-in scenario "
                        f"(built-ins: {', '.join(builtin_names())})")


def load(name_or_path: str | Path) -> Scenario:
    """Load and validate a scenario from a TOML file or a built-in name."""
    path = resolve(name_or_path)
    src = str(name_or_path)
    try:
        raw = path.read_bytes()
    except OSError as err:
        raise ScenarioError(f"{src}: cannot read: {err.strerror or err}") from None
    try:
        text = raw.decode("utf-8-sig")  # a UTF-8 byte-order mark is accepted
    except UnicodeDecodeError as err:
        raise ScenarioError(f"{src}: not UTF-8 text (byte {raw[err.start]:#04x} at offset "
                            f"{err.start}); save the file as UTF-8") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ScenarioError(f"{src}: not valid TOML: {err}") from None
    return from_dict(data, src)


_PART = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)((?:\[\d+\])*)$")


def _walk(data: dict[str, Any], path: str, src: str, create_last: bool) -> tuple[Any, Any]:
    """``(container, key or index)`` of the last element of a dotted path in a raw mapping."""
    node: Any = data
    parts = path.split(".")
    if not path or any(not p for p in parts):
        raise ScenarioError(f"{src}: field {path!r}: empty path element")
    for depth, part in enumerate(parts):
        mt = _PART.match(part)
        if not mt:
            raise ScenarioError(f"{src}: field {path}: malformed path element {part!r} (a name "
                                "with optional [index] suffixes, e.g. controller.k[1])")
        key, idx = mt.group(1), [int(i) for i in re.findall(r"\d+", mt.group(2))]
        last = depth == len(parts) - 1
        if not isinstance(node, dict):
            raise ScenarioError(f"{src}: field {path}: {key!r} is not inside a table")
        if key not in node:
            if key == "lambda_" and "lambda" in node:
                key = "lambda"
            elif not (last and not idx and create_last):
                have = ", ".join(sorted(node)) or "nothing"
                raise ScenarioError(f"{src}: field {path}: no field {key!r}"
                                    f"{suggest(key, sorted(node))} (have: {have})")
        if last and not idx:
            return node, key
        node_key: Any = key
        for k, i in enumerate(idx):
            target = node[node_key]
            if not isinstance(target, list):
                raise ScenarioError(f"{src}: field {path}: {part.split('[')[0]}"
                                    f"{''.join(f'[{j}]' for j in idx[:k])} is not a list "
                                    f"(got {target!r})")
            if i >= len(target):
                raise ScenarioError(f"{src}: field {path}: index {i} out of range (the list "
                                    f"has {len(target)} entries)")
            node, node_key = target, i
        if last:
            return node, node_key
        node = node[node_key]
    raise AssertionError("unreachable")  # pragma: no cover


def get_path(data: dict[str, Any], path: str, src: str = "path") -> Any:
    """The value at a dotted path such as ``controller.k[1]`` in a raw scenario mapping.

    Raises
    ------
    ScenarioError
        One line naming the path and what is there instead.
    """
    node, key = _walk(data, path, src, create_last=False)
    return node[key]


def set_path(data: dict[str, Any], path: str, value: Any, src: str = "override") -> None:
    """Set ``value`` at a dotted path such as ``controller.k[1]`` in a raw mapping."""
    node, key = _walk(data, path, src, create_last=True)
    node[key] = value


def scenario_dict(sc: Scenario) -> dict[str, Any]:
    """The scenario as a plain mapping (aliases used, provenance dropped)."""
    d = sc.model_dump(by_alias=True, exclude={"provenance"})
    return d


def with_overrides(sc: Scenario, overrides: dict[str, Any], src: str = "override") -> Scenario:
    """Return a new validated scenario with dotted-path overrides applied.

    Provenance follows the values: an override given as ``{value, tag, note}`` records its
    own tag and note; a plain override records ``tag = "override"`` with the value it
    replaced (and that value's tag and note) — an old note never stays on a new value.
    """
    data = scenario_dict(sc)
    replaced: dict[str, Any] = {}
    for path, value in overrides.items():
        try:
            replaced[path] = get_path(data, path, src)
        except ScenarioError:
            replaced[path] = None  # a new key: set_path says whether it may be created
        set_path(data, path, value, src)
    new = from_dict(data, src)
    return new.model_copy(update={"provenance": provenance_after(
        sc.provenance, replaced, new.provenance)})


def provenance_after(old: dict[str, dict[str, str]], replaced: dict[str, Any],
                     tagged: dict[str, dict[str, str]]) -> dict[str, dict[str, str]]:
    """Provenance of a scenario after overrides (the one rule, used by every override path).

    ``old`` is the base scenario's provenance, ``replaced`` maps each overridden path to the
    value it replaced, ``tagged`` the provenance the overrides carried themselves
    (``{value, tag, note}``).  Entries at or below an overridden path are dropped; a tagged
    override keeps its tag and note; a plain one gets ``tag = "override"`` and a note with the
    replaced value (and that value's tag and note).
    """
    prov = {k: v for k, v in old.items()
            if not any(k == p or k.startswith((f"{p}.", f"{p}[")) for p in replaced)}
    for path, was_value in replaced.items():
        if path in tagged:
            prov[path] = tagged[path]
            continue
        was = old.get(path)
        note = f"was {was_value!r}" + (f" ({was['tag']}: {was['note']})" if was else "")
        prov[path] = {"tag": "override", "note": note}
    for path, entry in tagged.items():  # tags inside an overridden table
        prov.setdefault(path, entry)
    return prov


def _with(self: Scenario, **overrides: Any) -> Scenario:
    """Return a copy with dotted-path overrides, e.g. ``sc.with_(**{"actuator.v_max": 10})``."""
    return with_overrides(self, overrides)


# the method lives here, beside with_overrides: the schema knows nothing of loading
Scenario.with_ = _with  # type: ignore[attr-defined]


def parse_value(text: str) -> Any:
    """Parse the right-hand side of ``--set key=value`` as a TOML value (fallback: string)."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text
