"""Imports point down the layers of docs/architecture.md (no module imports a higher layer)."""

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "dynsurf"

#: layer of each top-level module or package of dynsurf (docs/architecture.md, bottom = 0)
RANK = {"core": 0, "_numba_cache": 0, "blocks": 1, "metrics": 1, "plants": 2,
        "scenarios": 3, "loops": 4, "plots": 5, "results": 6, "engine": 7, "study_plots": 8,
        "studies": 9, "sweeps": 9, "tuning": 9, "interop": 7, "envs": 9, "progress": 8.5,
        "__init__": 9.5, "reports": 9.7, "cli": 10}


#: modules that belong to another layer than their package (the sweeps' CLI is CLI)
MODULE_LAYER = {"dynsurf.sweeps.cli": "cli", "dynsurf.sweeps.__main__": "cli",
                "dynsurf.tuning.cli": "cli", "dynsurf.tuning.calibrate_cli": "cli",
                "dynsurf.reports.cli": "cli"}


def _layer(module: str) -> str:
    if module in MODULE_LAYER:
        return MODULE_LAYER[module]
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def _typing_only(tree: ast.AST) -> set[int]:
    """Ids of the nodes inside ``if TYPE_CHECKING:`` blocks (imports for annotations only)."""
    out: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and getattr(node.test, "id", "") == "TYPE_CHECKING":
            for sub in node.body:
                out |= {id(n) for n in ast.walk(sub)}
    return out


def _imports(path: Path):
    tree = ast.parse(path.read_text(encoding="utf-8"))
    skip = _typing_only(tree)
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0 \
                and node.module.split(".")[0] == "dynsurf":
            if node.module == "dynsurf":
                for alias in node.names:
                    yield node.lineno, f"dynsurf.{alias.name}"
            else:
                yield node.lineno, node.module
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] == "dynsurf":
                    yield node.lineno, alias.name


def _modules():
    for path in sorted(SRC.rglob("*.py")):
        rel = path.relative_to(SRC.parent).with_suffix("")
        yield ".".join(rel.parts), path


def test_every_module_has_a_layer():
    tops = {_layer(m) for m, _ in _modules()}
    assert tops <= set(RANK), f"no layer for {sorted(tops - set(RANK))}"


@pytest.mark.parametrize("module, path", list(_modules()), ids=lambda v: str(v))
def test_imports_point_down(module, path):
    me = _layer(module) if not module.endswith("dynsurf.__init__") else "__init__"
    up = []
    for line, target in _imports(path):
        tgt = _layer(target)
        if tgt == "__version__":
            continue
        if RANK.get(tgt, 99) > RANK[me]:
            up.append(f"{module}:{line} imports {target}")
    assert not up, "; ".join(up)
