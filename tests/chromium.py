"""Headless Chromium for the tests, driven over the DevTools protocol on a pipe (no port, no websocket).

    with Chromium.start(tmp_path) as browser:     # pytest.skip (with the reason) when there is no chromium
        page = browser.open("http://127.0.0.1:8018/")
        page.evaluate("document.title")
        page.screenshot(tmp_path / "page.png")

`--remote-debugging-pipe` makes Chromium read DevTools commands on its fd 3 and write replies and events
on its fd 4, each message a JSON text ended by a NUL byte (Chromium's DevTools protocol documentation).
A small Python trampoline puts our pipe ends on those two numbers, then becomes Chromium.
"""

from __future__ import annotations

import base64
import contextlib
import fcntl
import json
import os
import queue
import shutil
import subprocess
import sys
import threading
from pathlib import Path
from typing import Any

import pytest

FLAGS = (
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
    "--disable-default-apps", "--disable-extensions", "--mute-audio", "--hide-scrollbars",
)  # fmt: skip
TIMEOUT_S = 30.0
# Runs in the child: puts the two pipe ends on fds 3 and 4, then becomes chromium.
TRAMPOLINE = (
    "import os, sys\n"
    "commands, replies = int(sys.argv[1]), int(sys.argv[2])\n"
    "os.dup2(commands, 3); os.dup2(replies, 4); os.close(commands); os.close(replies)\n"
    "os.execv(sys.argv[3], sys.argv[3:])\n"
)


def chromium_binary() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser")


class Chromium:
    """One headless browser process and its DevTools pipe."""

    def __init__(self, proc: subprocess.Popen, commands: int, replies: int) -> None:
        self.proc, self._commands = proc, commands
        self._next_id = 0
        self._waiting: dict[int, queue.Queue] = {}
        self._lock = threading.Lock()
        self._reader = threading.Thread(target=self._read, args=(replies,), daemon=True)
        self._reader.start()

    @classmethod
    def start(cls, tmp_path: Path, width: int = 1400, height: int = 2000) -> Chromium:
        binary = chromium_binary()
        if binary is None:
            pytest.skip("no chromium: install Debian's package (apt-get install -y chromium) to run this test")
        to_browser_r, to_browser_w = os.pipe()
        from_browser_r, from_browser_w = os.pipe()
        profile = tmp_path / "chromium-profile"
        profile.mkdir(exist_ok=True)
        args = [
            binary,
            *FLAGS,
            f"--user-data-dir={profile}",
            f"--window-size={width},{height}",
            "--remote-debugging-pipe",
            "about:blank",
        ]
        ends = [fcntl.fcntl(fd, fcntl.F_DUPFD, 10) for fd in (to_browser_r, from_browser_w)]  # clear of 3 and 4
        for fd in (to_browser_r, from_browser_w):
            os.close(fd)
        with open(tmp_path / "chromium.log", "wb") as log:
            proc = subprocess.Popen(
                [sys.executable, "-c", TRAMPOLINE, *map(str, ends), *args],
                pass_fds=ends,
                stdin=subprocess.DEVNULL,
                stdout=log,
                stderr=log,
            )
        for fd in ends:
            os.close(fd)
        browser = cls(proc, to_browser_w, from_browser_r)
        try:
            browser.send("Browser.getVersion")
        except Exception:
            browser.close()
            raise
        return browser

    def send(self, method: str, params: dict[str, Any] | None = None, session: str | None = None) -> dict[str, Any]:
        """Send one command and wait for its reply's `result` (RuntimeError on a protocol error)."""
        with self._lock:
            self._next_id += 1
            ident = self._next_id
            box: queue.Queue = queue.Queue(maxsize=1)
            self._waiting[ident] = box
        message: dict[str, Any] = {"id": ident, "method": method, "params": params or {}}
        if session is not None:
            message["sessionId"] = session
        os.write(self._commands, json.dumps(message).encode() + b"\0")
        try:
            reply = box.get(timeout=TIMEOUT_S)
        except queue.Empty:
            raise TimeoutError(f"chromium did not answer {method} within {TIMEOUT_S} s") from None
        if "error" in reply:
            raise RuntimeError(f"{method}: {reply['error']}")
        return reply.get("result", {})

    def open(self, url: str) -> Page:
        """A new tab showing `url`."""
        target = self.send("Target.createTarget", {"url": "about:blank"})["targetId"]
        session = self.send("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
        page = Page(self, session)
        page.send("Page.enable")
        page.send("Page.navigate", {"url": url})
        return page

    def _read(self, fd: int) -> None:
        buffer = b""
        with os.fdopen(fd, "rb", buffering=0) as stream:
            while chunk := stream.read(1 << 16):
                buffer += chunk
                *messages, buffer = buffer.split(b"\0")
                for raw in messages:
                    message = json.loads(raw)
                    box = self._waiting.pop(message.get("id", -1), None)
                    if box is not None:
                        box.put(message)  # events (no id) are not needed here

    def close(self) -> None:
        if self.proc.poll() is None:
            with contextlib.suppress(OSError, RuntimeError, TimeoutError):
                self.send("Browser.close")
        with contextlib.suppress(OSError):
            os.close(self._commands)
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(timeout=10)

    def __enter__(self) -> Chromium:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class Page:
    """One tab, attached with its own DevTools session."""

    def __init__(self, browser: Chromium, session: str) -> None:
        self.browser, self.session = browser, session

    def send(self, method: str, params: dict[str, Any] | None = None) -> dict[str, Any]:
        return self.browser.send(method, params, self.session)

    def evaluate(self, expression: str) -> Any:
        """The value of a JavaScript expression in the page (its exception raises RuntimeError)."""
        result = self.send("Runtime.evaluate", {"expression": expression, "returnByValue": True})
        if "exceptionDetails" in result:
            raise RuntimeError(f"{expression}: {result['exceptionDetails'].get('text')}")
        return result["result"].get("value")

    def screenshot(self, path: Path) -> Path:
        """A PNG of the whole page (not only the window) at `path`."""
        data = self.send("Page.captureScreenshot", {"format": "png", "captureBeyondViewport": True})["data"]
        path.write_bytes(base64.b64decode(data))
        return path
