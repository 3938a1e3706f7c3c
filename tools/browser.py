"""Screenshots of a web page (a Meshcat replay or a live Meshcat URL) in headless Chromium,
with hard deadlines.

Chromium is driven through the DevTools protocol on a pipe (``--remote-debugging-pipe``: fd 3
in, fd 4 out, messages are JSON ended by a NUL byte), so the screenshot is taken when the *page*
says it has drawn: after its load event, a ``<canvas>`` exists and a number of animation frames
have run. There is no virtual-time budget (which could stall on software WebGL) and the GL path
is chosen explicitly (SwiftShader), not left to Chromium's deprecated automatic fallback. Each
attempt runs in its own process group with a fresh profile and is killed as a group at its
deadline; the next attempt starts clean.
"""
from __future__ import annotations

import base64
import fcntl
import json
import os
import select
import shutil
import signal
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, List, Optional

CHROMIUM_FLAGS = (
    "--headless=new", "--no-sandbox", "--disable-gpu", "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader", "--disable-quic", "--disable-background-networking",
    "--disable-component-update", "--no-first-run", "--disable-sync",
    "--disable-dev-shm-usage", "--disable-extensions", "--mute-audio",
    "--remote-debugging-pipe",
)

#: JavaScript awaited before the screenshot: a canvas is on the page and ``frames`` animation
#: frames have been drawn since (Meshcat renders on requestAnimationFrame).
_DRAWN = """new Promise((resolve) => {{
  let n = 0;
  function tick() {{
    if (document.querySelector('canvas') && ++n >= {frames}) resolve('drawn');
    else requestAnimationFrame(tick);
  }}
  requestAnimationFrame(tick);
}})"""


class BrowserError(RuntimeError):
    """Chromium is missing, failed, or missed its deadline on every attempt."""


@dataclass
class Attempt:
    """One try: how long it took [s] and how it ended ('ok', 'timeout', or an error text)."""
    seconds: float
    outcome: str


@dataclass
class Screenshot:
    png: bytes
    attempts: List[Attempt] = field(default_factory=list)


class _DevTools:
    """A minimal DevTools-protocol client over Chromium's debugging pipe."""

    def __init__(self, proc: subprocess.Popen, to_browser: int, from_browser: int,
                 deadline: float):
        self.proc, self._w, self._r, self.deadline = proc, to_browser, from_browser, deadline
        self._buf = b""
        self._next_id = 0
        self.events: List[Dict[str, Any]] = []

    def _read_message(self) -> Dict[str, Any]:
        while b"\0" not in self._buf:
            left = self.deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError("deadline passed")
            ready, _, _ = select.select([self._r], [], [], left)
            if not ready:
                raise TimeoutError("deadline passed")
            chunk = os.read(self._r, 1 << 20)
            if not chunk:
                raise BrowserError(f"chromium closed the pipe (exit {self.proc.poll()})")
            self._buf += chunk
        msg, self._buf = self._buf.split(b"\0", 1)
        return json.loads(msg)

    def call(self, method: str, params: Optional[dict] = None,
             session: Optional[str] = None) -> Dict[str, Any]:
        self._next_id += 1
        msg: Dict[str, Any] = {"id": self._next_id, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        os.write(self._w, json.dumps(msg).encode() + b"\0")
        while True:
            reply = self._read_message()
            if reply.get("id") == self._next_id:
                if "error" in reply:
                    raise BrowserError(f"{method}: {reply['error'].get('message')}")
                return reply.get("result", {})
            self.events.append(reply)

    def wait_event(self, method: str) -> Dict[str, Any]:
        for i, ev in enumerate(self.events):
            if ev.get("method") == method:
                return self.events.pop(i)
        while True:
            ev = self._read_message()
            if ev.get("method") == method:
                return ev
            self.events.append(ev)


def _one_attempt(url: str, width: int, height: int, frames: int, deadline_s: float,
                 log_path: Path, script: Optional[str] = None) -> bytes:
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        raise BrowserError("chromium is not installed (apt-get install chromium)")
    profile = tempfile.mkdtemp(prefix="drake_imp_chromium_")
    to_browser_r, to_browser_w = os.pipe()
    from_browser_r, from_browser_w = os.pipe()
    proc = None
    try:
        with open(log_path, "ab") as log:
            # The child sees the pipe ends as fd 3 (its input) and fd 4 (its output).
            def child_fds():
                high_r = fcntl.fcntl(to_browser_r, fcntl.F_DUPFD, 10)
                high_w = fcntl.fcntl(from_browser_w, fcntl.F_DUPFD, 10)
                os.dup2(high_r, 3)
                os.dup2(high_w, 4)
            proc = subprocess.Popen(
                [exe, *CHROMIUM_FLAGS, f"--user-data-dir={profile}",
                 f"--window-size={width},{height}", "about:blank"],
                stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                pass_fds=(3, 4), preexec_fn=child_fds,
                start_new_session=True)
        os.close(to_browser_r)
        os.close(from_browser_w)
        to_browser_r = from_browser_w = -1
        cdp = _DevTools(proc, to_browser_w, from_browser_r, time.monotonic() + deadline_s)
        target = cdp.call("Target.createTarget", {"url": "about:blank"})["targetId"]
        session = cdp.call("Target.attachToTarget",
                           {"targetId": target, "flatten": True})["sessionId"]
        cdp.call("Page.enable", session=session)
        cdp.call("Emulation.setDeviceMetricsOverride", {
            "width": width, "height": height, "deviceScaleFactor": 1, "mobile": False},
            session=session)
        cdp.call("Page.navigate", {"url": url}, session=session)
        cdp.wait_event("Page.loadEventFired")
        if script:
            cdp.call("Runtime.evaluate", {"expression": script}, session=session)
        drawn = cdp.call("Runtime.evaluate", {"expression": _DRAWN.format(frames=frames),
                                              "awaitPromise": True, "returnByValue": True},
                         session=session)
        if drawn.get("result", {}).get("value") != "drawn":
            raise BrowserError(f"page did not draw: {drawn}")
        shot = cdp.call("Page.captureScreenshot", {"format": "png"}, session=session)
        try:
            cdp.call("Browser.close")
        except (BrowserError, TimeoutError, OSError):
            pass
        return base64.b64decode(shot["data"])
    finally:
        for fd in (to_browser_r, to_browser_w, from_browser_r, from_browser_w):
            if fd >= 0:
                try:
                    os.close(fd)
                except OSError:
                    pass
        if proc is not None:
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
            proc.wait()
        shutil.rmtree(profile, ignore_errors=True)


def screenshot(url: str, *, width: int = 800, height: int = 600, frames: int = 30,
               attempts: int = 3, deadline_s: float = 15.0,
               log_path: Optional[Path] = None, script: Optional[str] = None) -> Screenshot:
    """PNG bytes of ``url`` (``file://`` or ``http://``) once it has drawn ``frames`` animation
    frames with a canvas on the page. Each attempt must finish within ``deadline_s`` seconds
    or its whole process group is killed; raise BrowserError when every attempt failed
    (the message lists each attempt's outcome; Chromium's own output is in ``log_path``).
    ``script``: JavaScript run after the page has loaded (e.g. open Meshcat's control panel)."""
    if url.startswith("file://"):
        from urllib.parse import unquote, urlparse
        if not Path(unquote(urlparse(url).path)).is_file():
            raise BrowserError(f"no such file: {url}")
    log_path = Path(log_path) if log_path else Path(tempfile.gettempdir()) / "chromium.log"
    tries: List[Attempt] = []
    for _ in range(attempts):
        t0 = time.monotonic()
        try:
            png = _one_attempt(url, width, height, frames, deadline_s, log_path, script)
        except TimeoutError:
            tries.append(Attempt(time.monotonic() - t0, "timeout"))
            continue
        except (BrowserError, OSError, ValueError, KeyError) as e:
            if isinstance(e, BrowserError) and "not installed" in str(e):
                raise
            tries.append(Attempt(time.monotonic() - t0, f"error: {e}"))
            continue
        tries.append(Attempt(time.monotonic() - t0, "ok"))
        return Screenshot(png=png, attempts=tries)
    raise BrowserError("no screenshot of " + url + ": " + "; ".join(
        f"attempt {i + 1} {a.outcome} after {a.seconds:.1f} s" for i, a in enumerate(tries))
        + f" (chromium log: {log_path})")
