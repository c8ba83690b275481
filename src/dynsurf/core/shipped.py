"""Files shipped in a dynsurf package's ``data/`` folder (sweeps, tuning specs), by name."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

__all__ = ["data_root", "find", "names"]


def data_root(package: str) -> Path:
    """The ``data/`` folder of ``package`` (e.g. ``dynsurf.sweeps``)."""
    return Path(str(resources.files(package) / "data"))


def names(package: str) -> list[str]:
    """The stems of the TOML files shipped with ``package``, sorted."""
    return sorted(p.stem for p in data_root(package).glob("*.toml"))


def find(path: str | Path, package: str) -> Path | None:
    """An existing file ``path``, or the shipped file of that name, or ``None``."""
    p = Path(path)
    if p.exists():
        return p
    cand = data_root(package) / f"{Path(str(path)).stem}.toml"
    if p.suffix in ("", ".toml") and len(p.parts) == 1 and cand.exists():
        return cand
    return None
