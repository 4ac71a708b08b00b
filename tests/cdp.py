"""A small Chrome DevTools Protocol client over Chromium's debugging pipe, for tests.

Chromium started with ``--remote-debugging-pipe`` reads commands on its fd 3 and
writes answers and events on its fd 4, one JSON object each, ended by a NUL byte
(the protocol: https://chromedevtools.github.io/devtools-protocol/). No driver, no
websocket, no package: the browser is Debian's, the client these few lines. A page
is one target attached in flat mode (its session id on every message); every request
it makes passes :meth:`Page` 's route, which lets loopback through and fails the rest.
"""

from __future__ import annotations

import base64
import contextlib
import fcntl
import json
import os
import subprocess
import tempfile
import threading
import time
import urllib.parse
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["Browser", "CdpError", "Page"]

LOOPBACK = {"127.0.0.1", "localhost", "::1", "[::1]"}


class CdpError(RuntimeError):
    """The browser answered a command with an error, or did not answer in time."""


class Browser:
    """Headless Chromium on a pipe; a context manager that closes it."""

    def __init__(self, executable: str, args: list[str] | None = None) -> None:
        self._profile = tempfile.TemporaryDirectory(prefix="cdp-")
        to_browser_r, self._to_browser = os.pipe()
        self._from_browser, from_browser_w = os.pipe()
        # the browser's ends, above 9 so that putting them at 3 and 4 clobbers neither
        ends = [fcntl.fcntl(fd, fcntl.F_DUPFD, 10) for fd in (to_browser_r, from_browser_w)]
        for fd in (to_browser_r, from_browser_w):
            os.close(fd)
        cmd = [
            executable,
            "--headless",
            "--remote-debugging-pipe",
            "--no-first-run",
            "--disable-gpu",
            "--disable-quic",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--no-default-browser-check",
            f"--user-data-dir={self._profile.name}",
            *(args or []),
            "about:blank",
        ]

        def at_3_and_4() -> None:  # in the child, before exec (closing other fds comes after)
            os.dup2(ends[0], 3)
            os.dup2(ends[1], 4)

        self.process = subprocess.Popen(
            cmd,
            pass_fds=(3, 4),
            preexec_fn=at_3_and_4,  # noqa: PLW1509 - dup2 only, no lock taken
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        for fd in ends:
            os.close(fd)
        self._next_id = 0
        self._lock = threading.Lock()
        self._answers: dict[int, dict[str, Any]] = {}
        self._answered = threading.Condition()
        self._listeners: list[Callable[[dict[str, Any]], None]] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        buffer = b""
        while True:
            try:
                chunk = os.read(self._from_browser, 1 << 16)
            except OSError:
                chunk = b""
            if not chunk:
                with self._answered:
                    self._answered.notify_all()
                return
            buffer += chunk
            *messages, buffer = buffer.split(b"\0")
            for raw in messages:
                msg = json.loads(raw)
                if "id" in msg:
                    with self._answered:
                        self._answers[msg["id"]] = msg
                        self._answered.notify_all()
                else:
                    for listener in list(self._listeners):
                        listener(msg)

    def post(
        self, method: str, params: dict[str, Any] | None = None, session: str | None = None
    ) -> int:
        """Send a command; its id (the answer is not awaited)."""
        with self._lock:
            self._next_id += 1
            msg: dict[str, Any] = {"id": self._next_id, "method": method, "params": params or {}}
            if session is not None:
                msg["sessionId"] = session
            os.write(self._to_browser, json.dumps(msg).encode() + b"\0")
            return self._next_id

    def send(
        self,
        method: str,
        params: dict[str, Any] | None = None,
        session: str | None = None,
        timeout_s: float = 60.0,
    ) -> dict[str, Any]:
        """Send a command and wait for its result; CdpError on an error or no answer."""
        ident = self.post(method, params, session)
        deadline = time.monotonic() + timeout_s
        with self._answered:
            while ident not in self._answers:
                left = deadline - time.monotonic()
                if left <= 0 or self.process.poll() is not None:
                    raise CdpError(f"{method}: no answer in {timeout_s:g} s")
                self._answered.wait(min(left, 0.5))
            msg = self._answers.pop(ident)
        if "error" in msg:
            raise CdpError(f"{method}: {msg['error'].get('message', msg['error'])}")
        result: dict[str, Any] = msg.get("result", {})
        return result

    def new_page(self, width: int, height: int) -> Page:
        target = self.send("Target.createTarget", {"url": "about:blank"})["targetId"]
        session = self.send("Target.attachToTarget", {"targetId": target, "flatten": True})
        return Page(self, session["sessionId"], width, height)

    def close(self) -> None:
        with contextlib.suppress(CdpError):  # it may close before it answers
            self.send("Browser.close", timeout_s=10.0)
        try:
            self.process.wait(timeout=20)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait(timeout=20)
        os.close(self._to_browser)
        self._reader.join(timeout=5)
        os.close(self._from_browser)
        self._profile.cleanup()

    def __enter__(self) -> Browser:
        return self

    def __exit__(self, *_: object) -> None:
        self.close()


class Page:
    """One tab: every request it makes goes through the loopback-only route."""

    def __init__(self, browser: Browser, session: str, width: int, height: int) -> None:
        self.browser, self.session = browser, session
        #: every URL the page asked for outside loopback (each one was failed)
        self.outside: list[str] = []
        browser._listeners.append(self._route)
        self.send("Fetch.enable", {"patterns": [{"urlPattern": "*"}]})
        self.send("Page.enable")
        self.send(
            "Emulation.setDeviceMetricsOverride",
            {"width": width, "height": height, "deviceScaleFactor": 1, "mobile": False},
        )

    def send(
        self, method: str, params: dict[str, Any] | None = None, timeout_s: float = 60.0
    ) -> dict[str, Any]:
        return self.browser.send(method, params, self.session, timeout_s)

    def _route(self, msg: dict[str, Any]) -> None:
        if msg.get("method") != "Fetch.requestPaused" or msg.get("sessionId") != self.session:
            return
        request = msg["params"]
        if urllib.parse.urlsplit(request["request"]["url"]).hostname in LOOPBACK:
            self.browser.post(
                "Fetch.continueRequest", {"requestId": request["requestId"]}, self.session
            )
        else:
            self.outside.append(request["request"]["url"])
            self.browser.post(
                "Fetch.failRequest",
                {"requestId": request["requestId"], "errorReason": "BlockedByClient"},
                self.session,
            )

    def goto(self, url: str, timeout_s: float = 120.0) -> None:
        answer = self.send("Page.navigate", {"url": url}, timeout_s)
        if answer.get("errorText"):
            raise CdpError(f"Page.navigate {url}: {answer['errorText']}")

    def evaluate(self, expression: str, timeout_s: float = 60.0) -> Any:
        """The value of a JavaScript expression (a promise is awaited)."""
        answer = self.send(
            "Runtime.evaluate",
            {"expression": expression, "returnByValue": True, "awaitPromise": True},
            timeout_s,
        )
        if "exceptionDetails" in answer:
            details = answer["exceptionDetails"]
            text = details.get("exception", {}).get("description") or details.get("text")
            raise CdpError(f"evaluate: {text}")
        return answer["result"].get("value")

    def wait_for(self, expression: str, timeout_s: float = 120.0) -> None:
        """Until ``expression`` is truthy in the page; CdpError when it never is."""
        deadline = time.monotonic() + timeout_s
        while not self.evaluate(f"Boolean({expression})"):
            if time.monotonic() > deadline:
                raise CdpError(f"{expression!r} not true in {timeout_s:g} s")
            time.sleep(0.2)

    def screenshot(self, path: Path) -> None:
        data = self.send("Page.captureScreenshot", {"format": "png"})["data"]
        path.write_bytes(base64.b64decode(data))
