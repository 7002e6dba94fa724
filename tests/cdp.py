"""A minimal Chrome DevTools Protocol client over ``--remote-debugging-pipe``, for page tests.

Why the pipe and not a websocket or playwright: it needs nothing but the browser (no
websocket library, no Node, no port to pick or to leak, no browser download), it is the
transport playwright itself uses with Chromium, and the browser dies with its pipe. Messages
are JSON, each ended by a NUL byte: commands go to the browser's fd 3, replies and events
come from its fd 4.
"""

from __future__ import annotations

import base64
import fcntl
import json
import os
import queue
import shutil
import subprocess
import tempfile
import threading
import time

#: Flags of Debian's chromium that draw WebGL 2 headless through SwiftShader (STACK.md).
FLAGS = ["--headless", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
         "--no-first-run", "--no-default-browser-check", "--disable-extensions",
         "--disable-background-networking", "--disable-component-update", "--mute-audio",
         "--hide-scrollbars", "--disable-gpu-vsync"]


def chromium_path() -> str | None:
    """The browser to test with: ``$SPECTRAMESH_CHROMIUM``, else chromium on the PATH."""
    env = os.environ.get("SPECTRAMESH_CHROMIUM")
    if env:
        return env
    for name in ("chromium", "chromium-browser", "google-chrome"):
        p = shutil.which(name)
        if p:
            return p
    return None


def chromium_for_tests(width: int, height: int) -> Chromium:
    """Start the browser for a page test; skip the test where there is none, but fail in
    CI (``$CI`` set), where .ci/run installs it."""
    import pytest  # only the page tests call this: the client itself needs no pytest

    exe = chromium_path()
    if exe is None:
        if os.environ.get("CI"):
            pytest.fail("chromium is missing in CI: .ci/run installs it (apt-get install "
                        "chromium)")
        pytest.skip("chromium is not installed (apt-get install chromium): the page tests "
                    "in a real browser are skipped")
    return Chromium(exe, width=width, height=height)


class CDPError(RuntimeError):
    """The browser answered a command with an error, or did not answer in time."""


class Chromium:
    """One headless browser with one page, driven over the DevTools pipe.

    ``events`` collects every event of the page (method, params) in arrival order.
    """

    def __init__(self, executable: str, width: int = 1200, height: int = 900):
        self._profile = tempfile.mkdtemp(prefix="spectramesh-chromium-")
        cmd_r, self._cmd_w = os.pipe()  # we write commands, the browser reads fd 3
        self._out_r, out_w = os.pipe()  # the browser writes fd 4, we read

        def wire():  # in the child, before exec: the pipe ends become fds 3 and 4
            # via fds >= 10 first, in case a pipe end itself is 3 or 4
            a = fcntl.fcntl(cmd_r, fcntl.F_DUPFD, 10)
            b = fcntl.fcntl(out_w, fcntl.F_DUPFD, 10)
            os.dup2(a, 3)  # dup2 leaves the copies inheritable
            os.dup2(b, 4)

        self.proc = subprocess.Popen(
            [executable, *FLAGS, "--remote-debugging-pipe", f"--user-data-dir={self._profile}",
             f"--window-size={width},{height}", "about:blank"],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            preexec_fn=wire, close_fds=False)  # Python's own fds are not inheritable
        os.close(cmd_r)
        os.close(out_w)
        self._next_id = 0
        self._replies: dict[int, dict] = {}
        self._cond = threading.Condition()
        self.events: queue.Queue = queue.Queue()
        self._all_events: list[tuple[str, dict]] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        self.session = None
        target = self.send("Target.createTarget", {"url": "about:blank"})["targetId"]
        self.session = self.send("Target.attachToTarget",
                                 {"targetId": target, "flatten": True})["sessionId"]
        for domain in ("Page", "Runtime", "Log"):
            self.send(f"{domain}.enable")
        self.send("Emulation.setDeviceMetricsOverride",
                  {"width": width, "height": height, "deviceScaleFactor": 1, "mobile": False})

    # ---------------------------------------------------------------- transport

    def _read(self) -> None:
        buf = b""
        while True:
            try:
                chunk = os.read(self._out_r, 1 << 16)
            except OSError:
                chunk = b""
            if not chunk:
                with self._cond:
                    self._replies[-1] = {"error": {"message": "the browser closed its pipe"}}
                    self._cond.notify_all()
                return
            buf += chunk
            while b"\0" in buf:
                raw, buf = buf.split(b"\0", 1)
                msg = json.loads(raw)
                if "id" in msg:
                    with self._cond:
                        self._replies[msg["id"]] = msg
                        self._cond.notify_all()
                else:
                    ev = (msg.get("method", ""), msg.get("params", {}))
                    self._all_events.append(ev)
                    self.events.put(ev)

    def send(self, method: str, params: dict | None = None, timeout: float = 30.0) -> dict:
        """Send a command (to the page once attached) and return its result."""
        with self._cond:
            self._next_id += 1
            mid = self._next_id
        msg = {"id": mid, "method": method, "params": params or {}}
        if self.session and not method.startswith(("Target.", "Browser.")):
            msg["sessionId"] = self.session
        os.write(self._cmd_w, json.dumps(msg).encode() + b"\0")
        deadline = time.monotonic() + timeout
        with self._cond:
            while mid not in self._replies:
                if -1 in self._replies:
                    raise CDPError(f"{method}: the browser closed its pipe")
                left = deadline - time.monotonic()
                if left <= 0:
                    raise CDPError(f"{method}: no reply in {timeout} s")
                self._cond.wait(left)
            reply = self._replies.pop(mid)
        if "error" in reply:
            raise CDPError(f"{method}: {reply['error'].get('message')}")
        return reply.get("result", {})

    # ---------------------------------------------------------------- page helpers

    def navigate(self, url: str, timeout: float = 30.0) -> None:
        """Open ``url`` and wait for its load event."""
        while not self.events.empty():
            self.events.get_nowait()
        res = self.send("Page.navigate", {"url": url})
        if "errorText" in res:
            raise CDPError(f"{url}: {res['errorText']}")
        if "loaderId" not in res:  # same document (only the fragment changed): no load
            return
        deadline = time.monotonic() + timeout
        while True:
            try:
                method, _ = self.events.get(timeout=max(0.01, deadline - time.monotonic()))
            except queue.Empty:
                raise CDPError(f"{url}: no load event in {timeout} s") from None
            if method == "Page.loadEventFired":
                return

    def evaluate(self, expression: str, timeout: float = 30.0):
        """Return the value of a JavaScript expression (promises awaited)."""
        res = self.send("Runtime.evaluate", {"expression": expression, "returnByValue": True,
                                             "awaitPromise": True}, timeout=timeout)
        if "exceptionDetails" in res:
            d = res["exceptionDetails"]
            what = d.get("exception", {}).get("description") or d.get("text")
            raise CDPError(f"{expression!r} threw: {what}")
        return res.get("result", {}).get("value")

    def wait_for(self, expression: str, timeout: float = 20.0, interval: float = 0.05):
        """Poll ``expression`` until it is truthy; return its value."""
        deadline = time.monotonic() + timeout
        while True:
            v = self.evaluate(expression)
            if v:
                return v
            if time.monotonic() > deadline:
                raise CDPError(f"{expression!r} still falsy after {timeout} s")
            time.sleep(interval)

    def click(self, x: float, y: float) -> None:
        """A left click at CSS pixel ``(x, y)`` of the viewport."""
        for kind in ("mousePressed", "mouseReleased"):
            self.send("Input.dispatchMouseEvent", {"type": kind, "x": x, "y": y,
                                                   "button": "left", "clickCount": 1})

    def screenshot(self):
        """Return the viewport as an ``(H, W, 3) uint8`` array."""
        import io

        import numpy as np
        from PIL import Image

        png = base64.b64decode(self.send("Page.captureScreenshot", {"format": "png"})["data"])
        return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))

    def console_errors(self) -> list[str]:
        """Console errors, uncaught exceptions and error log entries seen so far."""
        out = []
        for method, p in self._all_events:
            if method == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
                out.append(" ".join(str(a.get("value", a.get("description", "")))
                                    for a in p.get("args", [])))
            elif method == "Runtime.exceptionThrown":
                d = p.get("exceptionDetails", {})
                out.append(d.get("exception", {}).get("description") or d.get("text", ""))
            elif method == "Log.entryAdded" and p.get("entry", {}).get("level") == "error":
                out.append(p["entry"].get("text", ""))
        return out

    def close(self) -> None:
        try:
            self.send("Browser.close", timeout=5.0)
        except CDPError:
            pass
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        for fd in (self._cmd_w, self._out_r):
            try:
                os.close(fd)
            except OSError:
                pass
        shutil.rmtree(self._profile, ignore_errors=True)
