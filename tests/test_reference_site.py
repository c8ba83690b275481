"""The documentation site (mkdocs + mkdocstrings) builds strictly: a warning is an error.

A broken link between the guides, a docstring parameter that is not in the signature or a
malformed numpydoc section fails this test, with mkdocs' own message.
"""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _roles():
    spec = importlib.util.spec_from_file_location("griffe_sphinx_roles",
                                                  ROOT / "tools" / "griffe_sphinx_roles.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.skipif(importlib.util.find_spec("mkdocs") is None
                    or importlib.util.find_spec("mkdocstrings_handlers") is None,
                    reason="mkdocs / mkdocstrings[python] not installed (pip install -e "
                           "'.[docs]'; the test extra includes them)")
def test_the_site_builds_strictly(tmp_path):
    site = tmp_path / "site"
    proc = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--quiet",
                           "-f", str(ROOT / "mkdocs.yml"), "-d", str(site)],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-4000:] + proc.stdout[-2000:]
    api = (site / "api" / "index.html").read_text(encoding="utf-8")
    # the top-level API is documented, from the docstrings, with working cross-references
    for name in ("simulate", "simulate_batch", "load", "controller", "plant", "Result",
                 "Scenario", "with_overrides"):
        assert f'id="dynsurf.{name}"' in api, name
    assert 'id="dynsurf.tuning.tune.tune"' in api
    assert "Parameters:" in api and "autorefs-internal" in api
    assert ":func:`" not in api and ":class:`" not in api
    params = (site / "reference" / "parameters" / "index.html").read_text(encoding="utf-8")
    assert "varpi" in params and "<table>" in params


@pytest.mark.skipif(importlib.util.find_spec("griffe") is None,
                    reason="griffe not installed (it comes with mkdocstrings[python])")
def test_sphinx_roles_become_optional_cross_references():
    rewrite = _roles().rewrite
    out = rewrite("see :func:`~dynsurf.engine.simulate.simulate` and :class:`Result`",
                  "dynsurf.results.result")
    assert out == ('see <autoref identifier="dynsurf.engine.simulate.simulate" optional>'
                   '<code>simulate</code></autoref> and <autoref identifier='
                   '"dynsurf.results.result.Result" optional><code>Result</code></autoref>')
    assert rewrite(":meth:`Scenario.with_()`", "m").endswith("<code>Scenario.with_()</code>"
                                                              "</autoref>")
    assert rewrite("no roles, ``code``") == "no roles, ``code``"
