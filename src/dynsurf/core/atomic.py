"""Atomic file output: a file is complete or absent, and a failed write names the file.

Every output of dynsurf (run files, reproduction tables and figures, sweep manifests) goes
through :func:`write_bytes` / :func:`write_text` (one file) or :class:`FileSet` (several files
that must appear together).  Each file is written to a temporary sibling, flushed and
``fsync``-ed, then renamed over the target (``os.replace`` is atomic on POSIX), so a crash or a
full disk leaves the previous version intact.  Errors are :class:`OutputError`, one line
naming the file and the cause.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from types import TracebackType
from typing import IO, Any

__all__ = ["FileSet", "OutputError", "write_bytes", "write_text", "write_with"]


class OutputError(OSError):
    """An output file could not be written; the message is one line naming the file."""


def _describe(err: BaseException) -> str:
    if isinstance(err, OSError):
        return err.strerror or str(err)
    return str(err) or type(err).__name__


def _tmp_for(path: Path) -> tuple[int, str]:
    return tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".part")


def write_with(path: str | Path, writer: Callable[[IO[bytes]], Any]) -> Path:
    """Write ``path`` atomically by calling ``writer(binary file)``; return the path.

    Raises
    ------
    OutputError
        When the folder cannot be created or the write, flush or rename fails (the target
        keeps its previous content, the temporary file is removed).
    """
    target = Path(path)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = _tmp_for(target)
    except OSError as err:
        raise OutputError(f"{target}: cannot write: {_describe(err)}") from None
    try:
        with os.fdopen(fd, "wb") as fh:
            writer(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, target)
    except BaseException as err:
        Path(tmp).unlink(missing_ok=True)
        if isinstance(err, (OSError, ValueError, TypeError)):
            raise OutputError(f"{target}: cannot write: {_describe(err)}") from None
        raise
    return target


def write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically."""
    return write_with(path, lambda fh: fh.write(data))


def write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    return write_bytes(path, text.encode("utf-8"))


class FileSet:
    """Several files that appear together or not at all (as far as a file system allows).

    Files are staged as temporary siblings while the ``with`` block runs; on success they are
    renamed into place one after the other (the previous versions stay until then); on any
    error every staged file is removed and the previous versions are untouched.

    Examples
    --------
    >>> with FileSet() as fs:                                       # doctest: +SKIP
    ...     fs.write_text("out/run.json", "{}")
    ...     fs.write_with("out/run.csv", lambda fh: fh.write(b"t\\n"))
    """

    def __init__(self) -> None:
        self._staged: list[tuple[str, Path]] = []

    def write_with(self, path: str | Path, writer: Callable[[IO[bytes]], Any]) -> Path:
        """Stage ``path`` (written by ``writer``); it appears when the block succeeds."""
        target = Path(path)
        try:
            target.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = _tmp_for(target)
        except OSError as err:
            raise OutputError(f"{target}: cannot write: {_describe(err)}") from None
        self._staged.append((tmp, target))
        try:
            with os.fdopen(fd, "wb") as fh:
                writer(fh)
                fh.flush()
                os.fsync(fh.fileno())
        except (OSError, ValueError, TypeError) as err:
            raise OutputError(f"{target}: cannot write: {_describe(err)}") from None
        return target

    def write_bytes(self, path: str | Path, data: bytes) -> Path:
        """Stage ``data`` for ``path``."""
        return self.write_with(path, lambda fh: fh.write(data))

    def write_text(self, path: str | Path, text: str) -> Path:
        """Stage ``text`` (UTF-8) for ``path``."""
        return self.write_bytes(path, text.encode("utf-8"))

    def __enter__(self) -> FileSet:
        return self

    def __exit__(self, et: type[BaseException] | None, ev: BaseException | None,
                 tb: TracebackType | None) -> None:
        if et is None:
            try:
                for tmp, target in self._staged:
                    os.replace(tmp, target)
            except OSError as err:
                self._discard()
                raise OutputError(f"{target}: cannot write: {_describe(err)}") from None
            self._staged = []
        else:
            self._discard()

    def _discard(self) -> None:
        for tmp, _ in self._staged:
            Path(tmp).unlink(missing_ok=True)
        self._staged = []
