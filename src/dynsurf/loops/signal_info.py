r"""What every recorded signal of the two loop families means, its unit and its equation.

The tables :data:`CHEN2016` (P1, SISO) and :data:`LIU2016` (P2, MIMO) hold one
:class:`SignalInfo` per signal *pattern*: ``s{i}`` stands for ``s1, s2, …`` (step ``i``),
``e{j}`` for the error of subsystem ``j``, ``s{j}_{i}`` for step ``i`` of subsystem ``j``, and
``{state}`` for a plant state recorded under its own name.  A test checks that every name the
families record (:func:`dynsurf.loops.chen2016_pack.signal_names`,
:func:`dynsurf.loops.liu2016_pack.signal_names`) has an entry, so a new signal cannot be added
without one.  ``docs/reference/signals.md`` is generated from these tables by :func:`markdown`
(``python -m dynsurf.loops.signal_info --markdown``); a test fails when it is out of date.

Units are rules (:class:`Unit`) over the plant's units, which a scenario gives in its optional
``[plant.units]`` table (keyed by state and input name, and ``t`` for time); :func:`unit_of`
resolves a rule to a concrete unit (``"m/s"``), or ``None`` when the scenario gives no unit for
a quantity the rule needs.  Notation: ``[q]`` is the unit of ``q``; ``[y]`` the output's
(subsystem ``j``: ``[y_j]``), ``[u]`` the plant input's (the actuator output), ``[t]`` time's,
``[x_{j,i}]`` the unit of state ``i`` of subsystem ``j``, ``1`` dimensionless.
"""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

_SUP = str.maketrans("0123456789-", "⁰¹²³⁴⁵⁶⁷⁸⁹⁻")
_UNSUP = str.maketrans("⁰¹²³⁴⁵⁶⁷⁸⁹⁻", "0123456789-")


@dataclass(frozen=True)
class Unit:
    """How a signal's unit follows from the plant's units.

    Attributes
    ----------
    of : str
        The base quantity: ``"y"`` (the loop's output, subsystem ``j``'s for P2), ``"u"`` (the
        plant input), ``"x"`` (P2: the state ``x_{j,i}`` of the signal's step), ``"state"``
        (a plant state: its own unit), ``"t"`` (time) or ``"1"`` (dimensionless).
    time : int
        Power of the time unit multiplied in (``-1``: per second, ``1``: times seconds).
    step : bool
        One more ``1/[t]`` per step above the first (P1: ``z_i = y^{(i−1)}``).
    inverse : bool
        The reciprocal of the base unit (before the time factor).
    """

    of: str
    time: int = 0
    step: bool = False
    inverse: bool = False

    def rule(self, family: str) -> str:
        """The rule in the notation of the module docstring (``"[y]/[t]"``)."""
        if self.of == "1":
            return "1"
        base = {"y": "[y_j]" if family == "liu2016" else "[y]", "u": "[u]",
                "x": "[x_{j,i}]", "state": "the state's own unit", "t": "[t]"}[self.of]
        if self.inverse:
            base = f"1/{base}"
        if self.step:
            return f"{base}/[t]^(i−1)"
        if self.time < 0:
            return f"{base}/[t]" + (f"^{-self.time}" if self.time < -1 else "")
        if self.time > 0:
            return f"{base}·[t]" + (f"^{self.time}" if self.time > 1 else "")
        return base


@dataclass(frozen=True)
class SignalInfo:
    """One recorded signal (pattern) of a family.

    Attributes
    ----------
    pattern : str
        The name, with ``{i}`` (step), ``{j}`` (subsystem) or ``{state}`` (a plant state).
    meaning : str
        One line for people.
    unit : Unit
        How its unit follows from the plant's units.
    eq : str
        The paper's equation(s) and the section of the specification of the papers.
    """

    pattern: str
    meaning: str
    unit: Unit
    eq: str

    def regex(self) -> re.Pattern[str]:
        """A full-match regex of the pattern (``{i}``, ``{j}`` capture digits)."""
        out = re.escape(self.pattern)
        for key in ("i", "j"):
            out = out.replace(re.escape("{" + key + "}"), f"(?P<{key}>[0-9]+)")
        return re.compile(out)


_Y, _U, _ONE, _T = Unit("y"), Unit("u"), Unit("1"), Unit("t")
_STATE = SignalInfo("{state}", "a plant state, recorded under the name the scenario gives it",
                    Unit("state"), "the plant's f (P1 eq. 1, P2 eq. 1)")

#: P1 (Chen, Shi, Nan, Ren 2016), SISO: the signals of :mod:`dynsurf.loops.chen2016`.
CHEN2016: tuple[SignalInfo, ...] = (
    SignalInfo("y", "plant output y = x_1", _Y, "P1 eq. 1; spec §1.2"),
    SignalInfo("y_d", "reference y_d", _Y, "spec §2.1, §2.2 (eq. 71 for the trapezoid)"),
    SignalInfo("yd_dot", "time derivative of the reference, ẏ_d", Unit("y", -1),
               "spec §1.4"),
    SignalInfo("e", "tracking error e = y − y_d", _Y, "P1 eq. 21; spec §1.4"),
    SignalInfo("u", "practical control: the controller's output, before the actuator", _U,
               "P1 eq. 45; spec §1.4"),
    SignalInfo("v", "applied input: the actuator's output, sat(u) with a saturation", _U,
               "P1 eq. 2; spec §1.1"),
    SignalInfo("W_norm", "Euclidean norm ‖Ŵ‖ of the network weights", _U,
               "P1 eq. 46 (Ŵ law); spec §1.4"),
    SignalInfo("eps_hat", "estimate ε̂_N of the approximation-error bound", _U,
               "P1 eq. 46 (ε̂_N law); spec §1.4"),
    SignalInfo("int_e", "integral ∫₀ᵗ e dτ of the integral sliding surface", Unit("y", 1),
               "P1 eq. 21; spec §1.4"),
    SignalInfo("nn_term", "network term Ŵᵀφ(X) of the control law", _U,
               "P1 eqs. 20, 45; spec §1.3-1.4"),
    SignalInfo("robust_term", "robust term ε̂_N tanh(s_n/δ) of the control law", _U,
               "P1 eq. 45; spec §1.4"),
    SignalInfo("s{i}", "error surface of step i: s_1 = e + λ∫e, s_i = z_i − β_i",
               Unit("y", step=True), "P1 eqs. 21-41; spec §1.4"),
    SignalInfo("beta{i}", "filtered virtual control β_i (τ_i β̇_i + β_i = z̄_i)",
               Unit("y", step=True), "P1 eqs. 24-40; spec §1.4"),
    SignalInfo("z{i}", "canonical coordinate z_i (z_1 = y, z_{i+1} = ż_i)",
               Unit("y", step=True), "P1 eqs. 7-12; spec §1.2"),
    _STATE,
)

#: P2 (Liu, Wang, Zhang 2016), MIMO: the signals of :mod:`dynsurf.loops.liu2016`, per
#: subsystem ``j`` (and step ``i``).
LIU2016: tuple[SignalInfo, ...] = (
    SignalInfo("y{j}", "output y_j = x_{j,1}", _Y, "P2 eq. 1; spec §3.1"),
    SignalInfo("y_d{j}", "reference y_jd", _Y, "P2 eq. 60; spec §3.6"),
    SignalInfo("yd_dot{j}", "time derivative of the reference, ẏ_jd", Unit("y", -1),
               "Assumption 1; spec §3.1"),
    SignalInfo("e{j}", "tracking error e_j = y_j − y_jd", _Y, "P2 eq. 4; spec §3.3"),
    SignalInfo("rho{j}", "performance function ς_j(t) = (ς_0 − ς_∞)e^(−l t) + ς_∞", _Y,
               "P2 eq. 4; spec §3.3"),
    SignalInfo("lower{j}", "lower prescribed bound ς_j M_j (−δ_j ς_j or −ς_j)", _Y,
               "P2 eqs. 5-6; spec §3.3"),
    SignalInfo("upper{j}", "upper prescribed bound ς_j M̄_j (ς_j or δ_j ς_j)", _Y,
               "P2 eqs. 5-6; spec §3.3"),
    SignalInfo("margin{j}", "distance of e_j to the nearer bound (negative outside)", _Y,
               "P2 eqs. 5-6; spec §3.3"),
    SignalInfo("rel_margin{j}", "margin relative to the performance function, margin/ς_j",
               _ONE, "P2 eqs. 5-6; spec §3.3"),
    SignalInfo("z{j}_1", "transformed error z_{j,1} = S⁻¹(e_j/ς_j)", _ONE,
               "P2 eqs. 7-9; spec §3.3"),
    SignalInfo("r{j}", "gain r_j = ∂z_{j,1}/∂e_j of the error transformation",
               Unit("y", inverse=True), "P2 eqs. 11-13; spec §3.3"),
    SignalInfo("h{j}", "h_j = ẏ_jd + ς̇_j e_j/ς_j of the error transformation",
               Unit("y", -1), "P2 eqs. 11-13; spec §3.3"),
    SignalInfo("v{j}", "controller output v_j, the hysteresis input", _U,
               "P2 eqs. 38, 61 (corrected: spec §3.9)"),
    SignalInfo("u{j}", "plant input u_j, the actuator (hysteresis) output", _U,
               "P2 eqs. 2-3; spec §3.2"),
    SignalInfo("rho_hat{j}", "estimate ρ̂_j of the hysteresis bound ρ_j = b̄_j/c_j", _U,
               "P2 eqs. 37, 45; spec §3.5"),
    SignalInfo("guard{j}", "number of accepted steps with the regularised law's guard active",
               _ONE, "spec §3.7 item 1"),
    SignalInfo("law_term{j}", "the control law's term added to −ρ̂_j (σ²/(τη), regularised or "
               "corrected)", _U, "P2 eq. 38; spec §3.7 item 1, §3.9"),
    SignalInfo("min_margin{j}", "smallest margin so far", _Y, "P2 eqs. 5-6; spec §3.3"),
    SignalInfo("min_rel_margin{j}", "smallest relative margin so far", _ONE,
               "P2 eqs. 5-6; spec §3.3"),
    SignalInfo("t_min_margin{j}", "time of the smallest margin so far", _T, "spec §3.8"),
    SignalInfo("t_first_violation{j}", "time of the first bound violation (−1: none yet)", _T,
               "spec §3.8"),
    SignalInfo("s{j}_{i}", "error surface s_{j,i} (s_{j,1} = z_{j,1}, else x_{j,i} − x^c_{j,i})",
               Unit("x"), "P2 eqs. 15, 25, 35; spec §3.5 (step 1: dimensionless)"),
    SignalInfo("sigma{j}_{i}", "compensated error σ_{j,i} = s_{j,i} − a_{j,i}", Unit("x"),
               "P2 eqs. 20, 30, 40; spec §3.5 (step 1: dimensionless)"),
    SignalInfo("eta{j}_{i}", "prediction error η_{j,i} (step 1: z_{j,1} − x̂_{j,1})",
               Unit("x"), "P2 eqs. 21, 31, 41; spec §3.5 (step 1: dimensionless)"),
    SignalInfo("a{j}_{i}", "compensating signal a_{j,i} (a_{j,1} held at 0 without a step-1 "
               "network: it feeds nothing then)", Unit("x"),
               "P2 eqs. 19, 29, 39; spec §3.5 (step 1: dimensionless)"),
    SignalInfo("xhat{j}_{i}", "serial-parallel model state x̂_{j,i}", Unit("x"),
               "P2 eqs. 22, 32, 42; spec §3.5 (step 1: dimensionless)"),
    SignalInfo("nn{j}_{i}", "network output ω̂_{j,i}ᵀθ_{j,i} (0 without a network)",
               Unit("x", -1), "P2 eq. 10, 16; spec §3.4-3.5"),
    SignalInfo("xc{j}_{i}", "filtered virtual control x^c_{j,i}", Unit("x"),
               "P2 eqs. 17, 27; spec §3.5"),
    SignalInfo("xd{j}_{i}", "virtual control x^d_{j,i} (the filter's input)", Unit("x"),
               "P2 eqs. 16, 26; spec §3.5"),
    SignalInfo("xc_dot{j}_{i}", "time derivative of the filtered virtual control", Unit("x", -1),
               "P2 eqs. 17, 27; spec §3.5"),
    SignalInfo("W_norm{j}_{i}", "Euclidean norm ‖ω̂_{j,i}‖ of step i's network weights",
               Unit("x", -1), "P2 eqs. 24, 34, 44; spec §3.5"),
    _STATE,
)

FAMILIES: dict[str, tuple[SignalInfo, ...]] = {"chen2016": CHEN2016, "liu2016": LIU2016}
TITLES = {"chen2016": "P1 — Chen, Shi, Nan, Ren (2016), SISO (`controller.type = \"chen2016\"`)",
          "liu2016": "P2 — Liu, Wang, Zhang (2016), MIMO (`controller.type = \"liu2016\"`)"}


def lookup(family: str, name: str, states: Sequence[str] = ()
           ) -> tuple[SignalInfo, dict[str, int]]:
    """The entry of a recorded signal and its indices (``{"j": 2, "i": 1}``).

    Parameters
    ----------
    family : str
        ``"chen2016"`` or ``"liu2016"``.
    name : str
        A recorded signal name.
    states : sequence of str
        The plant's state names (recorded as ``{state}``).

    Raises
    ------
    KeyError
        The family does not record ``name`` (one line naming the family).
    """
    try:
        table = FAMILIES[family]
    except KeyError:
        raise KeyError(f"no signal table for family {family!r} (have: "
                       f"{', '.join(FAMILIES)})") from None
    if name in states:
        return _STATE, {}
    for info in table:
        if info is _STATE:
            continue
        m = info.regex().fullmatch(name)
        if m:
            return info, {k: int(v) for k, v in m.groupdict().items()}
    raise KeyError(f"{family} records no signal {name!r} (see docs/reference/signals.md)")


# ----------------------------------------------------------------------------- concrete units
def _split_time(unit: str, t: str) -> tuple[str, int]:
    """``"m/s²"`` with ``t = "s"`` → ``("m", -2)``; a unit without ``/t`` → ``(unit, 0)``."""
    m = re.fullmatch(rf"(.+)/{re.escape(t)}([⁰¹²³⁴⁵⁶⁷⁸⁹]*)", unit)
    if m is None:
        return unit, 0
    return m.group(1), -int(m.group(2).translate(_UNSUP) or 1)


def _times(unit: str, t: str, power: int) -> str:
    """``unit · t^power``, folding powers of ``t`` into a trailing ``/t``."""
    head, k = _split_time(unit, t)
    k += power
    if k == 0:
        return head
    if k < 0:
        return f"{head}/{t}" + (str(-k).translate(_SUP) if k < -1 else "")
    return f"{head}·{t}" + (str(k).translate(_SUP) if k > 1 else "")


def _paren(unit: str) -> str:
    return f"({unit})" if any(c in unit for c in "/·* ") else unit


def _plant_units(scenario: Mapping[str, Any]) -> tuple[dict[str, str], list[str], list[str],
                                                        list[str]]:
    plant = scenario.get("plant", {}) or {}
    units = dict(plant.get("units", {}) or {})
    if plant.get("type") == "python":
        return units, [], ["y"], ["u"]
    return (units, list(plant.get("states", [])), list(plant.get("outputs", [])),
            list(plant.get("inputs", [])))


def time_unit(scenario: Mapping[str, Any]) -> str:
    """The unit of time: ``plant.units.t``, default ``"s"`` (that of ``simulation.dt``)."""
    return str(_plant_units(scenario)[0].get("t", "s"))


def family_of(scenario: Mapping[str, Any]) -> str:
    """The family (``controller.type``) of a scenario given as plain data."""
    return str((scenario.get("controller", {}) or {}).get("type", "chen2016"))


def unit_of(scenario: Mapping[str, Any], name: str) -> str | None:
    """The concrete unit of recorded signal ``name`` of a run of ``scenario``.

    Parameters
    ----------
    scenario : mapping
        The scenario as plain data (``Result.scenario``); its ``plant.units`` give the units.
    name : str
        A recorded signal.

    Returns
    -------
    str or None
        The unit (``"m/s"``); ``""`` for a dimensionless signal; ``None`` when the scenario
        gives no unit for a quantity the rule needs, or the family does not record ``name``.
    """
    units, states, outputs, inputs = _plant_units(scenario)
    family = family_of(scenario)
    try:
        info, idx = lookup(family, name, states)
    except KeyError:
        return None
    rule = info.unit
    if rule.of == "1":
        return ""
    if rule.of == "state":
        return units.get(name)
    j = idx.get("j", 1) - 1
    if rule.of == "t":
        return time_unit(scenario)
    if rule.of == "u":
        base = units.get(inputs[j]) if j < len(inputs) else None
    elif rule.of == "y":
        base = units.get(outputs[j]) if j < len(outputs) else None
    else:  # "x": state i of subsystem j (step 1's z-coordinates are dimensionless)
        i = idx.get("i", 1)
        if i == 1 and family == "liu2016" and info.pattern.split("{")[0] in _STEP1_FREE:
            return ""
        heads = [states.index(y) for y in outputs if y in states]
        k = heads[j] + i - 1 if j < len(heads) else -1
        base = units.get(states[k]) if 0 <= k < len(states) else None
    if base is None:
        return None
    if rule.inverse:
        base = f"1/{_paren(base)}"
    power = rule.time - (idx.get("i", 1) - 1 if rule.step else 0)
    if power == 0:
        return base
    return _times(base, time_unit(scenario), power)


#: P2 step-1 signals that live in the transformed (dimensionless) coordinate ``z_{j,1}``.
_STEP1_FREE = ("s", "sigma", "eta", "a", "xhat")


def label(scenario: Mapping[str, Any], name: str, text: str | None = None) -> str:
    """An axis label: ``text`` (default ``name``) with the unit in brackets when known."""
    unit = unit_of(scenario, name)
    text = name if text is None else text
    return f"{text} [{unit}]" if unit else text


# ----------------------------------------------------------------------------- reference
def markdown() -> str:
    """``docs/reference/signals.md``: every family's signal table, with units and equations."""
    lines = [
        "# Recorded signals",
        "",
        "<!-- generated by `python -m dynsurf.loops.signal_info --markdown` from",
        "     src/dynsurf/loops/signal_info.py; do not edit (tests/test_plots.py checks it) -->",
        "",
        "Every run records these signals (`Result.names`, the columns of the CSV).",
        "`{i}` is a step (1 … n), `{j}` a subsystem (1 … m), `{state}` a plant state under the",
        "name the scenario gives it. Units are rules over the plant's units, which a scenario",
        "gives in its optional `[plant.units]` table, keyed by state and input name and `t` for",
        "time (default `s`, the unit of `simulation.dt`), for example",
        "",
        "```toml",
        "[plant.units]",
        'x1 = "m"',
        'x2 = "m/s"',
        'v = "N"',
        't = "s"',
        "```",
        "",
        "Notation: `[y]` is the unit of the output (P2: `[y_j]`, of subsystem j's output),",
        "`[u]` of the plant input (the actuator's output), `[t]` of time, `[x_{j,i}]` of state i",
        "of subsystem j, `1` dimensionless. Figures label their axes with the concrete units",
        "(`dynsurf.loops.signal_info.unit_of`); a quantity without a unit in the scenario gets",
        "an axis label without one. Equation numbers are the papers'; the sections are those",
        "of the specification (spec §…).",
        "",
    ]
    for family, table in FAMILIES.items():
        lines += [f"## {TITLES[family]}", "", "| signal | meaning | unit | equation |",
                  "|---|---|---|---|"]
        for info in table:
            lines.append(f"| `{info.pattern}` | {info.meaning} | {info.unit.rule(family)} | "
                         f"{info.eq} |")
        lines.append("")
    lines += ["P2 signals of step 1 (`s{j}_1`, `sigma{j}_1`, `eta{j}_1`, `a{j}_1`, `xhat{j}_1`)",
              "live in the transformed coordinate z_{j,1} and are dimensionless.", ""]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m dynsurf.loops.signal_info --markdown``: print the signal reference."""
    ap = argparse.ArgumentParser(prog="python -m dynsurf.loops.signal_info",
                                 description="print the reference of the recorded signals")
    ap.add_argument("--markdown", action="store_true", help="as Markdown (the default)")
    ap.parse_args(argv)
    sys.stdout.write(markdown())
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
