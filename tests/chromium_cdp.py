"""A small client of headless Chromium's DevTools protocol over ``--remote-debugging-pipe``.

Standard library only: Chromium reads commands on its fd 3 and writes replies and events on
its fd 4, each message one JSON object ending in a NUL byte.  No port is opened, so nothing
outside this process can talk to the browser.  Used by ``tests/test_report_browser.py``.
"""

from __future__ import annotations

import json
import os
import select
import shutil
import subprocess
import time
from pathlib import Path
from typing import Any

#: Executables of Debian's ``chromium`` package and of other installs, in the order tried.
CANDIDATES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")


def find_chromium() -> str | None:
    """The path of a Chromium executable, or ``None``."""
    env = os.environ.get("DYNSURF_CHROMIUM")
    if env:
        return env if Path(env).exists() else shutil.which(env)
    for name in CANDIDATES:
        path = shutil.which(name)
        if path:
            return path
    return None


def _high(fd: int) -> int:
    """``fd`` moved to a number of at least 10, inheritable (the original is closed)."""
    import fcntl

    new = fcntl.fcntl(fd, fcntl.F_DUPFD, 10)
    os.close(fd)
    os.set_inheritable(new, True)
    return new


class CDPError(RuntimeError):
    """A DevTools command failed, or the browser went away."""


class Browser:
    """Headless Chromium driven over a pipe.

    Parameters
    ----------
    exe : str
        The Chromium executable.
    profile : Path
        An empty folder for its profile (``--user-data-dir``).
    log : Path
        Where its stderr goes.
    """

    def __init__(self, exe: str, profile: Path, log: Path) -> None:
        cmd_r, self._w = os.pipe()  # we write commands; Chromium reads them as fd 3
        self._r, res_w = os.pipe()  # Chromium writes replies as fd 4; we read them
        # move the child's ends above 9, so that moving them onto 3 and 4 overwrites nothing
        cmd_r, res_w = (_high(cmd_r), _high(res_w))
        flags = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                 "--remote-debugging-pipe", f"--user-data-dir={profile}", "--no-first-run",
                 "--no-default-browser-check", "--disable-extensions", "--disable-sync",
                 "--disable-background-networking", "--disable-component-update",
                 "--mute-audio", "--hide-scrollbars", "about:blank"]
        shell = f'exec "$0" "$@" 3<&{cmd_r} 4>&{res_w} {cmd_r}<&- {res_w}>&-'
        self._log = log.open("wb")
        self.proc = subprocess.Popen(["bash", "-c", shell, exe, *flags], pass_fds=(cmd_r, res_w),
                                     stdin=subprocess.DEVNULL, stdout=self._log,
                                     stderr=subprocess.STDOUT)
        os.close(cmd_r)
        os.close(res_w)
        self._buf = b""
        self._id = 0
        self.events: list[dict[str, Any]] = []

    # ------------------------------------------------------------------ protocol
    def _recv(self, deadline: float) -> dict[str, Any]:
        while b"\0" not in self._buf:
            left = deadline - time.monotonic()
            if left <= 0:
                raise CDPError("timed out waiting for the browser")
            ready, _, _ = select.select([self._r], [], [], left)
            if not ready:
                continue
            chunk = os.read(self._r, 1 << 20)
            if not chunk:
                raise CDPError(f"the browser closed its pipe (exit code {self.proc.poll()})")
            self._buf += chunk
        msg, _, self._buf = self._buf.partition(b"\0")
        return json.loads(msg)

    def send(self, method: str, params: dict[str, Any] | None = None,
             session: str | None = None, timeout: float = 30.0) -> dict[str, Any]:
        """Send one command and return its result (events that arrive meanwhile are kept)."""
        self._id += 1
        msg: dict[str, Any] = {"id": self._id, "method": method, "params": params or {}}
        if session is not None:
            msg["sessionId"] = session
        os.write(self._w, json.dumps(msg).encode("utf-8") + b"\0")
        deadline = time.monotonic() + timeout
        while True:
            m = self._recv(deadline)
            if m.get("id") == self._id:
                if "error" in m:
                    raise CDPError(f"{method}: {m['error']}")
                return m.get("result", {})
            self.events.append(m)

    def wait_for(self, method: str, session: str | None = None,
                 timeout: float = 30.0) -> dict[str, Any]:
        """Wait for an event (also one already received) and return its parameters."""
        for k, e in enumerate(self.events):
            if e.get("method") == method and e.get("sessionId") == session:
                del self.events[k]
                return e.get("params", {})
        deadline = time.monotonic() + timeout
        while True:
            m = self._recv(deadline)
            if m.get("method") == method and m.get("sessionId") == session:
                return m.get("params", {})
            self.events.append(m)

    # ------------------------------------------------------------------ a page
    def open_page(self) -> str:
        """A new tab with every domain the checks need enabled; returns its session id."""
        target = self.send("Target.createTarget", {"url": "about:blank"})["targetId"]
        sid = self.send("Target.attachToTarget", {"targetId": target, "flatten": True}
                        )["sessionId"]
        for domain in ("Page", "Runtime", "Log", "Network"):
            self.send(f"{domain}.enable", session=sid)
        return sid

    def load(self, sid: str, url: str, timeout: float = 30.0) -> None:
        """Navigate and wait for the load event."""
        self.events = [e for e in self.events if e.get("method") != "Page.loadEventFired"]
        self.send("Page.navigate", {"url": url}, session=sid)
        self.wait_for("Page.loadEventFired", sid, timeout)

    def evaluate(self, sid: str, expression: str) -> Any:
        """The value of a JavaScript expression in the page."""
        r = self.send("Runtime.evaluate", {"expression": expression, "returnByValue": True},
                      session=sid)
        if "exceptionDetails" in r:
            raise CDPError(f"evaluate: {r['exceptionDetails']}")
        return r["result"].get("value")

    def problems(self, sid: str) -> list[str]:
        """Console errors, uncaught exceptions, failed loads and network requests so far."""
        out = []
        for e in self.events:
            if e.get("sessionId") != sid:
                continue
            m, p = e.get("method"), e.get("params", {})
            if m == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
                out.append("console.error: " + " ".join(str(a.get("value", a.get(
                    "description", ""))) for a in p.get("args", [])))
            elif m == "Runtime.exceptionThrown":
                out.append(f"exception: {p.get('exceptionDetails', {}).get('text', '')}")
            elif m == "Log.entryAdded" and p.get("entry", {}).get("level") == "error":
                out.append(f"log: {p['entry'].get('text', '')} {p['entry'].get('url', '')}")
            elif m == "Network.loadingFailed":
                out.append(f"load failed: {p.get('errorText', '')}")
            elif m == "Network.requestWillBeSent":
                url = p.get("request", {}).get("url", "")
                if not url.startswith(("file:", "data:", "about:")):
                    out.append(f"network request: {url}")
        return out

    def screenshot(self, sid: str, selector: str, path: Path, max_height: int = 6000) -> Path:
        """A PNG of the element ``selector`` (its top ``max_height`` CSS pixels)."""
        box = self.evaluate(sid, "(() => { const r = document.querySelector("
                                 + json.dumps(selector) + ").getBoundingClientRect(); "
                                 "return [r.left + scrollX, r.top + scrollY, r.width, r.height];"
                                 " })()")
        x, y, w, h = box
        r = self.send("Page.captureScreenshot", {
            "format": "png", "captureBeyondViewport": True,
            "clip": {"x": x, "y": y, "width": max(1, w), "height": max(1, min(h, max_height)),
                     "scale": 1}}, session=sid, timeout=60)
        import base64

        path.write_bytes(base64.b64decode(r["data"]))
        return path

    def close(self) -> None:
        """Close the browser (politely, then by force)."""
        try:
            self.send("Browser.close", timeout=5)
        except (CDPError, OSError):
            pass
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(10)
        for fd in (self._w, self._r):
            try:
                os.close(fd)
            except OSError:
                pass
        self._log.close()
