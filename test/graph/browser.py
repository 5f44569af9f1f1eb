"""Headless Chromium driven over the DevTools protocol on a pipe (no network port, no extra
Python package): open a page, wait, take screenshots. For tests that look at what a person sees.

Chromium runs with a fresh profile, no background networking, and a host resolver that resolves
nothing but 127.0.0.1, so the page it shows can only reach this machine.
"""

from __future__ import annotations

import base64
import io
import json
import os
import shutil
import subprocess
import tempfile
import time

import numpy as np

CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome")
FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
         "--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE 127.0.0.1",
         "--remote-debugging-pipe")


def chromium_executable() -> str | None:
    """Path of a Chromium on PATH, or None."""
    return next((p for p in map(shutil.which, CHROMIUM_NAMES) if p), None)


class HeadlessChromium:
    """One headless Chromium with one page; `close()` ends it (also as a context manager)."""

    def __init__(self, width: int = 1280, height: int = 800, timeout: float = 30.0):
        exe = chromium_executable()
        if exe is None:
            raise RuntimeError("no chromium on PATH")
        self.profile = tempfile.TemporaryDirectory(prefix="maryland-chromium-")
        to_chrome_r, self._to_chrome = os.pipe()
        self._from_chrome, from_chrome_w = os.pipe()

        def fds_3_and_4():               # --remote-debugging-pipe reads fd 3, writes fd 4
            r, w = os.dup(to_chrome_r), os.dup(from_chrome_w)   # never clobbered by the dup2s
            os.dup2(r, 3)
            os.dup2(w, 4)

        self.log = tempfile.TemporaryFile()
        self.proc = subprocess.Popen(
            [exe, *FLAGS, f"--user-data-dir={self.profile.name}",
             f"--window-size={width},{height}", "about:blank"],
            stdin=subprocess.DEVNULL, stdout=self.log, stderr=self.log,
            close_fds=False, preexec_fn=fds_3_and_4,   # close_fds would close 3 and 4 again
            start_new_session=True)
        os.close(to_chrome_r)
        os.close(from_chrome_w)
        self._buffer = b""
        self._next_id = 0
        self.timeout = timeout
        targets = self.call("Target.getTargets")["targetInfos"]
        page = next(t for t in targets if t["type"] == "page")
        self.session = self.call("Target.attachToTarget", targetId=page["targetId"],
                                 flatten=True)["sessionId"]
        self.call("Emulation.setDeviceMetricsOverride", session=True, width=width,
                  height=height, deviceScaleFactor=1, mobile=False)

    # protocol ------------------------------------------------------------------------------
    def _read_message(self, deadline: float) -> dict:
        while b"\0" not in self._buffer:
            if time.monotonic() > deadline:
                raise TimeoutError("no answer from chromium")
            chunk = os.read(self._from_chrome, 1 << 20)
            if not chunk:
                raise RuntimeError("chromium closed its DevTools pipe; its log:\n"
                                   + self.output()[-2000:])
            self._buffer += chunk
        raw, self._buffer = self._buffer.split(b"\0", 1)
        return json.loads(raw)

    def call(self, method: str, session: bool = False, **params) -> dict:
        """Send one DevTools command and return its result (events on the way are dropped)."""
        self._next_id += 1
        msg = {"id": self._next_id, "method": method, "params": params}
        if session:
            msg["sessionId"] = self.session
        os.write(self._to_chrome, json.dumps(msg).encode() + b"\0")
        deadline = time.monotonic() + self.timeout
        while True:
            reply = self._read_message(deadline)
            if reply.get("id") == self._next_id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply.get("result", {})

    # pages ---------------------------------------------------------------------------------
    def open(self, url: str, timeout: float = 30.0) -> None:
        """Navigate to `url` and wait until the page has loaded."""
        self.call("Page.navigate", session=True, url=url)
        deadline = time.monotonic() + timeout
        while True:
            try:                      # while the new page commits, the session may be between pages
                if self.evaluate("document.readyState") == "complete" and \
                        self.evaluate("location.href") != "about:blank":
                    return
            except RuntimeError:
                pass
            if time.monotonic() > deadline:
                raise TimeoutError(f"{url} did not load within {timeout:g} s")
            time.sleep(0.2)

    def screenshot(self) -> tuple[bytes, np.ndarray]:
        """The page as PNG bytes and as an (h, w, 3) uint8 array."""
        from PIL import Image
        png = base64.b64decode(self.call("Page.captureScreenshot", session=True,
                                         format="png")["data"])
        return png, np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))

    def evaluate(self, expression: str):
        """The value of a JavaScript expression in the page."""
        result = self.call("Runtime.evaluate", session=True, expression=expression,
                           returnByValue=True)
        return result.get("result", {}).get("value")

    def output(self) -> str:
        self.log.seek(0)
        return self.log.read().decode(errors="replace")

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                self.call("Browser.close")
            except (RuntimeError, TimeoutError, OSError):
                pass
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=10)
        for fd in (self._to_chrome, self._from_chrome):
            try:
                os.close(fd)
            except OSError:
                pass
        self.log.close()
        self.profile.cleanup()

    def __enter__(self) -> "HeadlessChromium":
        return self

    def __exit__(self, *exc) -> bool:
        self.close()
        return False
