"""One progress display for every long command (``reproduce``, ``sweep``).

On a terminal it is a :mod:`tqdm` bar redrawn in place; on any other stream (a log file, a
pipe, a CI console) it writes plain, complete lines, one every :data:`LOG_EVERY_S` seconds
and one at the end, and never a carriage return, so a log stays readable line by line.

Examples
--------
>>> import io
>>> log = io.StringIO()
>>> with ProgressBar(3, "demo", stream=log, every_s=0.0) as bar:
...     for _ in range(3):
...         bar.update(1)
>>> "\\r" in log.getvalue(), log.getvalue().splitlines()[-1].startswith("demo: 3/3 runs")
(False, True)
"""

from __future__ import annotations

import sys
import time
from types import TracebackType
from typing import IO

from tqdm import tqdm

#: Seconds between two plain lines on a stream that is not a terminal.
LOG_EVERY_S = 10.0
#: Longest plain line written (the message of the last run is cut to fit).
MAX_LINE = 100


def is_tty(stream: IO[str]) -> bool:
    """True when ``stream`` is an interactive terminal."""
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError, OSError):
        return False


class ProgressBar:
    """Runs done out of a total: a bar on a terminal, plain periodic lines elsewhere.

    Parameters
    ----------
    total : int or None
        Runs planned (``None`` when unknown: no percentage nor ETA).
    desc : str
        What is counted, e.g. the sweep's or the study's name.
    stream : file, optional
        Where to write (default ``sys.stderr``).
    initial : int
        Runs already done (a resumed sweep).
    enabled : bool
        ``False`` writes nothing (``--no-progress``).
    unit : str
        Plural noun of what is counted.
    every_s : float, optional
        Seconds between two plain lines off a terminal (default :data:`LOG_EVERY_S`).
    """

    def __init__(self, total: int | None, desc: str, stream: IO[str] | None = None, *,
                 initial: int = 0, enabled: bool = True, unit: str = "runs",
                 every_s: float | None = None) -> None:
        self.total = None if total is None else int(total)
        self.desc = desc
        self.stream = stream if stream is not None else sys.stderr
        self.done0 = self.done = int(initial)
        self.enabled = enabled
        self.unit = unit
        self.tty = is_tty(self.stream)
        self.every_s = LOG_EVERY_S if every_s is None else float(every_s)
        self.t0 = time.perf_counter()
        self._last = -float("inf")
        self._message = ""
        self._logged = -1
        self._bar: tqdm | None = None
        if enabled and self.tty:
            self._bar = tqdm(total=self.total, desc=desc, file=self.stream, initial=initial,
                             unit=" " + unit, dynamic_ncols=True, leave=True, smoothing=0.1)

    def update(self, n: int = 1, message: str = "") -> None:
        """Count ``n`` more runs done; ``message`` says what finished last."""
        self.done += int(n)
        self._message = message
        if not self.enabled:
            return
        if self._bar is not None:
            if message:
                self._bar.set_postfix_str(message[:40], refresh=False)
            self._bar.update(n)
            return
        now = time.perf_counter()
        last = self.total is not None and self.done >= self.total
        if now - self._last >= self.every_s or last:
            self._last = now
            self._write_line()

    def __call__(self, message: str) -> None:
        """One run done (the ``progress(message)`` callback of the studies)."""
        self.update(1, message)

    def line(self) -> str:
        """The current progress text (one line, at most :data:`MAX_LINE` characters)."""
        elapsed = time.perf_counter() - self.t0
        new = self.done - self.done0
        rate = new / elapsed if elapsed > 0 and new > 0 else 0.0
        fi = tqdm.format_interval
        if self.total:
            pct = 100.0 * self.done / self.total
            eta = fi((self.total - self.done) / rate) if rate > 0 else "?"
            text = (f"{self.desc}: {self.done}/{self.total} {self.unit} ({pct:.0f} %), "
                    f"elapsed {fi(elapsed)}, ETA {eta}")
        else:
            text = f"{self.desc}: {self.done} {self.unit}, elapsed {fi(elapsed)}"
        if self._message and len(text) + 3 < MAX_LINE:
            text = f"{text}: {self._message}"
        return text[:MAX_LINE]

    def _write_line(self) -> None:
        self.stream.write(self.line() + "\n")
        self.stream.flush()
        self._logged = self.done

    def close(self) -> None:
        """End the display (a final plain line when the last one is out of date)."""
        if not self.enabled:
            return
        if self._bar is not None:
            self._bar.close()
            self._bar = None
        elif self.done != self._logged and self.done > self.done0:
            self._write_line()

    def __enter__(self) -> ProgressBar:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()
