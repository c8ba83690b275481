"""Griffe extension for the API site: Sphinx cross-reference roles become autorefs links.

dynsurf's numpydoc docstrings cross-reference with Sphinx roles (``:func:`dynsurf.load```,
``:class:`~dynsurf.Result```).  mkdocstrings renders Markdown, where a role would show as
raw text, so before the docstrings are parsed every role is rewritten into an *optional*
mkdocs-autorefs reference: a link where the target is on the site, plain code where it is
not (a private helper, a module the site leaves out), never a build warning.  Used by
mkdocs.yml (``extensions: [tools/griffe_sphinx_roles.py]``).
"""

from __future__ import annotations

import re
from typing import Any

import griffe

#: ``:role:`target``` or ``:role:`~a.b.target```, the roles the docstrings use
ROLE = re.compile(r":(?:func|class|meth|attr|data|mod|exc|obj):`(~?)([\w.]+)(\(\))?`")


def rewrite(text: str, here: str = "") -> str:
    """``text`` with every Sphinx role replaced by an optional autorefs reference.

    ``~`` shows only the last component, as in Sphinx; a target without a dot is looked up
    beside ``here`` (the documented object's module).
    """

    def sub(m: re.Match[str]) -> str:
        tilde, target, call = m.group(1), m.group(2), m.group(3) or ""
        title = target.rsplit(".", 1)[-1] if tilde else target
        ident = target if "." in target or not here else f"{here}.{target}"
        return f'<autoref identifier="{ident}" optional><code>{title}{call}</code></autoref>'

    return ROLE.sub(sub, text)


class SphinxRoles(griffe.Extension):
    """Rewrite the roles of every docstring as it is loaded."""

    def on_instance(self, *, obj: griffe.Object, **kwargs: Any) -> None:  # noqa: D102
        if obj.docstring is not None:
            obj.docstring.value = rewrite(obj.docstring.value, obj.module.path)
