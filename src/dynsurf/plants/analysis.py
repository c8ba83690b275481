"""From a validated expression plant to the program each controller family compiles.

* P1 (``chen2016``): the plant's full dynamics ``ẋ = f(t, x, v)`` and its canonical
  coordinates ``z_1 = y``, ``z_{i+1} = ż_i`` (P1 eqs. 7-12, spec §1.2), derived by Lie
  derivatives (:mod:`dynsurf.plants.canonical`) and checked: relative degree equal to the
  number of states.  Coordinates the user gave are checked against the derived ones and
  used as written (so that their floating-point evaluation order is the user's).
* P2 (``liu2016``): the strict-feedback parts ``f_{j,i}``, ``g_{j,i}``, ``d_{j,i}`` of eq. 1,
  checked symbolically (:func:`dynsurf.plants.canonical.check_strict_feedback`).

sympy runs once per plant *structure* (names and expressions, not parameter values): the
result is memoised in the process and stored on disk beside the compiled plants, so a plant
that was analysed before costs no sympy at all (not even its import).
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
import threading
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from dynsurf.core.fnptr import CANON, DERIV, GAIN, REF, SF_D, SF_F, SF_G
from dynsurf.plants.codegen import CODEGEN_VERSION, PlantProgram, cache_dir

#: Bump when the analysis changes what it derives (old stored results are then ignored).
ANALYSIS_VERSION = 2

_LOCK = threading.Lock()
_MEMO: dict[str, dict[str, Any]] = {}


def rename_map(plant: Any) -> dict[str, str]:
    """Source text of every name of ``plant`` in the generated function."""
    ren = {"t": "t"}
    ren.update({s: f"x[{i}]" for i, s in enumerate(plant.states)})
    ren.update({s: f"u[{j}]" for j, s in enumerate(plant.inputs)})
    ren.update({s: f"p[{k}]" for k, s in enumerate(plant.params)})
    return ren


def structure(plant: Any, family: str) -> dict[str, Any]:
    """The part of a plant that determines its analysis and code (no parameter values)."""
    sf = plant.strict_feedback
    return {"family": family, "states": list(plant.states), "inputs": list(plant.inputs),
            "outputs": list(plant.outputs), "params": list(plant.params),
            "f": list(plant.f) if plant.f is not None else None,
            "sf": None if sf is None else {"f": list(sf.f), "g": list(sf.g),
                                           "d": list(sf.d_or_zero(len(plant.states)))},
            "z": list(plant.z) if plant.z is not None else None,
            "versions": [ANALYSIS_VERSION, CODEGEN_VERSION]}


def _key(struct: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(struct, sort_keys=True).encode()).hexdigest()[:24]


def _stored(key: str) -> dict[str, Any] | None:
    try:
        path = cache_dir() / f"analysis_{key}.json"
        return json.loads(path.read_text(encoding="utf-8")) if path.exists() else None
    except (OSError, ValueError):
        return None


def _store(key: str, result: dict[str, Any]) -> None:
    try:
        d = cache_dir()
        fd, tmp = tempfile.mkstemp(dir=d, prefix=f"analysis_{key}", suffix=".tmp")
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            json.dump(result, fh)
        os.replace(tmp, Path(d) / f"analysis_{key}.json")
    except OSError:
        pass  # the analysis is simply redone next time


def _symbols(plant: Any) -> dict[str, Any]:
    import sympy

    names = ["t", *plant.states, *plant.inputs, *plant.params]
    return {n: sympy.Symbol(n, real=True) for n in names}


def full_dynamics_code(plant: Any) -> list[str]:
    """Source of ``ẋ_k`` for every state (eq. 1 assembled for a strict-feedback plant)."""
    ren = rename_map(plant)
    if plant.f is not None:
        return [e.code(ren) for e in plant.parsed().f]
    sf = plant.parsed()
    out = []
    for k, (f, g, d) in enumerate(zip(sf.sf_f, sf.sf_g, sf.sf_d, strict=True)):
        drive = ren[sf.drive[k]]
        out.append(f"(({f.code(ren)}) + ({d.code(ren)})) + ({g.code(ren)}) * {drive}")  # eq. 1
    return out


def _full_dynamics_sympy(plant: Any, sym: dict[str, Any]) -> list[Any]:
    pp = plant.parsed()
    if plant.f is not None:
        return [e.to_sympy(sym) for e in pp.f]
    return [f.to_sympy(sym) + d.to_sympy(sym) + g.to_sympy(sym) * sym[pp.drive[k]]
            for k, (f, g, d) in enumerate(zip(pp.sf_f, pp.sf_g, pp.sf_d, strict=True))]


def _analyse_p1(plant: Any) -> dict[str, Any]:
    """sympy part of :func:`p1_program`: the code of z (derived, or the user's, checked)."""
    from dynsurf.plants.canonical import PlantClassError, canonical_form, compare_coordinates
    from dynsurf.plants.expr import sympy_code

    sym = _symbols(plant)
    f = _full_dynamics_sympy(plant, sym)
    states = [sym[s] for s in plant.states]
    y = plant.parsed().outputs[0].to_sympy(sym)
    form = canonical_form(f, states, sym[plant.inputs[0]], y, sym["t"], field="plant")
    ren = rename_map(plant)
    if plant.z is not None:
        given = [e.to_sympy(sym) for e in plant.parsed().z]
        diffs = compare_coordinates(given, list(form.z), field="plant.z")
        if diffs:
            raise PlantClassError(diffs[0] + (f" [+{len(diffs) - 1} more]"
                                              if len(diffs) > 1 else ""))
        z_code = [e.code(ren) for e in plant.parsed().z]
    else:
        z_code = [sympy_code(e, ren) for e in form.z]
    gain_params = sorted(str(s_) for s_ in form.input_gain.free_symbols
                         if str(s_) in plant.params)
    return {"z": z_code, "order": form.order, "z_derived": [str(e) for e in form.z],
            "input_gain": str(form.input_gain), "gain": sympy_code(form.input_gain, ren),
            "gain_params": gain_params}


def _analyse_p2(plant: Any) -> dict[str, Any]:
    from dynsurf.plants.canonical import check_strict_feedback

    sym = _symbols(plant)
    pp = plant.parsed()
    check_strict_feedback(plant.orders, [e.to_sympy(sym) for e in pp.sf_f],
                          [e.to_sympy(sym) for e in pp.sf_g], [e.to_sympy(sym) for e in pp.sf_d],
                          [sym[s] for s in plant.states], [sym[s] for s in plant.inputs],
                          field="plant.strict_feedback")
    return {"ok": True}


def analyse(plant: Any, family: str) -> dict[str, Any]:
    """The family's analysis of ``plant`` (memoised; stored on disk by structure).

    Raises
    ------
    dynsurf.plants.canonical.PlantClassError
        When the plant is outside the class the family's scheme assumes (one line).
    """
    struct = structure(plant, family)
    key = _key(struct)
    got = _MEMO.get(key)
    if got is not None:
        return got
    with _LOCK:
        got = _MEMO.get(key) or _stored(key)
        if got is None:
            got = _analyse_p1(plant) if family == "chen2016" else _analyse_p2(plant)
            _store(key, got)
        _MEMO[key] = got
        return got


_COMPILED: dict[tuple[Any, ...], Any] = {}


def _fast_key(plant: Any, family: str) -> tuple[Any, ...]:
    sf = plant.strict_feedback
    return (family, tuple(plant.states), tuple(plant.inputs), tuple(plant.outputs),
            tuple(plant.params), tuple(plant.f or ()), tuple(plant.z or ()),
            None if sf is None else (tuple(sf.f), tuple(sf.g), tuple(sf.d or ())))


def compiled_plant(plant: Any, family: str) -> Any:
    """The loaded plant function of ``plant`` for ``family`` (memoised by its expressions).

    Packing calls this for every run of a batch: after the first call it costs a dictionary
    look-up, not a new program (parameter values are not part of it).
    """
    key = _fast_key(plant, family)
    got = _COMPILED.get(key)
    if got is None:
        from dynsurf.plants.codegen import compile_program

        prog = p1_program(plant) if family == "chen2016" else p2_program(plant)
        got = _COMPILED.setdefault(key, compile_program(prog))
    return got


def p1_program(plant: Any) -> PlantProgram:
    """The DERIV and CANON sections of a SISO plant for P1's family."""
    res = analyse(plant, "chen2016")
    return PlantProgram(((DERIV, tuple(full_dynamics_code(plant))), (CANON, tuple(res["z"])),
                         (GAIN, (res["gain"],))),
                        label="expr plant (chen2016)")


def input_gain_test(plant: Any) -> tuple[list[str], Callable[[Sequence[float]], bool]]:
    """The parameters P1's input gain depends on, and a test ``ok(values)`` that the gain is
    finite and positive at ``t = 0``, ``x = x0`` for parameter ``values`` (in the order of
    ``plant.params``): the one evaluation behind :func:`check_input_gain`, reusable where the
    values change run after run (batches) without re-validating the scenario."""
    import math

    res = analyse(plant, "chen2016")
    gain = compiled_plant(plant, "chen2016").caller(GAIN, list(plant.x0), [0.0],
                                                     len(plant.params), 1)

    def ok(values: Sequence[float]) -> bool:
        b = float(gain(0.0, values)[0])
        return math.isfinite(b) and b > 0

    return list(res.get("gain_params", [])), ok


def check_input_gain(plant: Any) -> None:
    """Refuse parameter values that make P1's input gain ``b = ∂ż_n/∂v`` vanish at ``x0``.

    P1 assumes ``0 < b_1 < b`` (spec §1.2); the symbolic class check cannot see parameter
    values, so the compiled gain is evaluated at ``t = 0``, ``x = x0`` with the plant's
    values (a few microseconds once the plant is compiled).

    Raises
    ------
    ValueError
        One line naming the parameters the gain depends on.
    """
    names, gain_ok = input_gain_test(plant)
    if gain_ok(list(plant.params.values())):
        return
    res = analyse(plant, "chen2016")
    b = float(compiled_plant(plant, "chen2016").evaluate(
        GAIN, 0.0, plant.x0, [0.0], list(plant.params.values()), 1)[0])
    field = (f"plant.params.{names[0]}" if len(names) == 1
             else f"plant.params ({', '.join(names)})" if names else "plant")
    vals = ", ".join(f"{n} = {plant.params[n]!r}" for n in names)
    import math

    what = "not finite" if not math.isfinite(b) else ("zero" if b == 0 else "negative")
    raise ValueError(f"{field}: P1's input gain ∂ż{res['order']}/∂{plant.inputs[0]} = "
                     f"{res['input_gain']} is {what} ({b!r}) at x0"
                     f"{' with ' + vals if vals else ''}; the scheme assumes it positive "
                     "(spec §1.2)")


def p2_program(plant: Any) -> PlantProgram:
    """The SF_F, SF_G and SF_D sections of a strict-feedback plant for P2's family."""
    analyse(plant, "liu2016")
    ren = rename_map(plant)
    pp = plant.parsed()
    return PlantProgram(((SF_F, tuple(e.code(ren) for e in pp.sf_f)),
                         (SF_G, tuple(e.code(ren) for e in pp.sf_g)),
                         (SF_D, tuple(e.code(ren) for e in pp.sf_d)),
                         (DERIV, tuple(full_dynamics_code(plant)))),
                        label="expr plant (liu2016)")


def _reference_derivatives(ref: Any) -> dict[str, Any]:
    """``ẏ_d`` and ``ÿ_d`` of a reference expression, printed as code (sympy)."""
    import sympy

    from dynsurf.plants.expr import sympy_code

    names = ["t", *ref.params]
    sym = {n: sympy.Symbol(n, real=True) for n in names}
    y = ref.parsed().to_sympy(sym)
    d1 = sympy.diff(y, sym["t"])
    d2 = sympy.diff(d1, sym["t"])
    ren = {"t": "t", **{n: f"p[{k}]" for k, n in enumerate(ref.params)}}
    return {"d1": sympy_code(d1, ren), "d2": sympy_code(d2, ren)}


def compiled_reference(ref: Any) -> Any:
    """The compiled ``(y_d, ẏ_d, ÿ_d)`` of a reference expression (memoised, cached on disk).

    ``y_d`` is printed from the user's expression tree (its evaluation order); the two
    derivatives are sympy's, derived once per expression and stored beside the plants.
    """
    from dynsurf.plants.codegen import compile_program

    fkey = ("reference", ref.y_d, tuple(ref.params))
    got = _COMPILED.get(fkey)
    if got is not None:
        return got
    struct = {"reference": ref.y_d, "params": list(ref.params),
              "versions": [ANALYSIS_VERSION, CODEGEN_VERSION]}
    key = _key(struct)
    with _LOCK:
        res = _MEMO.get(key) or _stored(key)
        if res is None:
            res = _reference_derivatives(ref)
            _store(key, res)
        _MEMO[key] = res
    ren = {"t": "t", **{n: f"p[{k}]" for k, n in enumerate(ref.params)}}
    prog = PlantProgram(((REF, (ref.parsed().code(ren), res["d1"], res["d2"])),),
                        label=f"reference y_d = {ref.y_d}")
    return _COMPILED.setdefault(fkey, compile_program(prog))
