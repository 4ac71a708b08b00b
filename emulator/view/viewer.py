"""The live view's server: Rerun's own viewer process, on 127.0.0.1 only.

``tsitl up --view`` and ``tsitl view RUN_DIR`` start ``rerun --serve-web``
from the installed rerun-sdk (its web viewer is inside the package: nothing is
fetched) bound to 127.0.0.1: a gRPC port the ground logs to and an HTTP port
a browser opens. The server buffers what it was sent, so a browser that opens
the page late, or after the run, still sees the whole run.

The viewer runs with a configuration directory of its own (``config_dir``)
in which Rerun's usage analytics are off. Rerun's web page would still reach
out (its fonts, a new-version check, the web viewer's own analytics), so the
browser is given the page through :class:`OfflinePage`, a proxy on 127.0.0.1
that serves Rerun's files unchanged but for the page itself: the font links
are dropped and a guard, loaded before the viewer, refuses every request to
a host other than loopback. A view sends nothing anywhere.
"""

from __future__ import annotations

import http.server
import json
import logging
import os
import re
import socket
import subprocess
import threading
import time
import urllib.error
import urllib.parse
import urllib.request
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType

from emulator.runtime.lifetime import death_signal, terminate
from protocol.extras import require

__all__ = ["GUARD", "OfflinePage", "ViewServer", "free_tcp_port", "offline_index"]

log = logging.getLogger(__name__)

HOST = "127.0.0.1"


def free_tcp_port() -> int:
    """A TCP port the OS says is free on 127.0.0.1 now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((HOST, 0))
        return int(s.getsockname()[1])


def _listening(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.settimeout(0.2)
        return s.connect_ex((HOST, port)) == 0


#: loaded before the viewer: any request to a host other than loopback is refused in the page
GUARD = """<script>
(function () {
  "use strict";
  const LOOPBACK = new Set(["127.0.0.1", "localhost", "[::1]", "::1"]);
  const local = (u) => {
    try { return LOOPBACK.has(new URL(String(u), location.href).hostname); }
    catch (e) { return false; }
  };
  const refuse = (u) => new TypeError("tsitl view is offline: not fetched: " + u);
  const fetch0 = window.fetch.bind(window);
  window.fetch = function (input, init) {
    const u = (input && input.url) || input;
    return local(u) ? fetch0(input, init) : Promise.reject(refuse(u));
  };
  const open0 = XMLHttpRequest.prototype.open;
  XMLHttpRequest.prototype.open = function (method, u, ...rest) {
    if (!local(u)) { throw refuse(u); }
    return open0.call(this, method, u, ...rest);
  };
  if (navigator.sendBeacon) {
    const beacon0 = navigator.sendBeacon.bind(navigator);
    navigator.sendBeacon = (u, data) => local(u) && beacon0(u, data);
  }
  const WS0 = window.WebSocket;
  window.WebSocket = function (u, protocols) {
    if (!local(u)) { throw refuse(u); }
    return new WS0(u, protocols);
  };
  window.WebSocket.prototype = WS0.prototype;
})();
</script>
"""

_REMOTE_LINK = re.compile(r"<link\b[^>]*https?://(?!127\.0\.0\.1|localhost)[^>]*>", re.S)


def offline_index(page: str) -> str:
    """Rerun's index.html without remote links and with :data:`GUARD` first in its head."""
    page = _REMOTE_LINK.sub("", page)
    head = page.find("<head>")
    at = head + len("<head>") if head >= 0 else 0
    return page[:at] + GUARD + page[at:]


@dataclass
class OfflinePage:
    """An HTTP proxy on 127.0.0.1 in front of Rerun's web viewer (a thread of this process)."""

    upstream_port: int
    port: int = 0
    _server: http.server.ThreadingHTTPServer | None = field(default=None, repr=False)

    def start(self) -> OfflinePage:
        upstream = f"http://{HOST}:{self.upstream_port}"

        class Handler(http.server.BaseHTTPRequestHandler):
            def do_GET(self) -> None:
                path = urllib.parse.urlsplit(self.path).path
                try:
                    with urllib.request.urlopen(upstream + (path or "/"), timeout=30) as up:
                        body = up.read()
                        kind = up.headers.get("Content-Type", "application/octet-stream")
                        status = up.status
                except urllib.error.HTTPError as exc:
                    self.send_error(exc.code)
                    return
                except OSError as exc:
                    self.send_error(502, f"the viewer is not answering: {exc}")
                    return
                if path in ("", "/", "/index.html"):
                    body = offline_index(body.decode()).encode()
                self.send_response(status)
                self.send_header("Content-Type", kind)
                self.send_header("Content-Length", str(len(body)))
                self.send_header("Cache-Control", "no-store")
                self.end_headers()
                self.wfile.write(body)

            def log_message(self, format: str, *args: object) -> None:
                log.debug("view page: " + format, *args)

        self._server = http.server.ThreadingHTTPServer((HOST, self.port), Handler)
        self._server.daemon_threads = True
        self.port = int(self._server.server_address[1])
        threading.Thread(target=self._server.serve_forever, name="view-page", daemon=True).start()
        return self

    def stop(self) -> None:
        if self._server is not None:
            self._server.shutdown()
            self._server.server_close()
            self._server = None


@dataclass
class ViewServer:
    """A running Rerun viewer server; a context manager that stops it."""

    grpc_port: int
    #: Rerun's own web server (not for the browser: :attr:`page` is the offline proxy)
    rerun_web_port: int
    process: subprocess.Popen[bytes]
    proxy: OfflinePage | None = None

    @property
    def web_port(self) -> int:
        assert self.proxy is not None
        return self.proxy.port

    @property
    def url(self) -> str:
        """Where an SDK logs to (RecordingStream.connect_grpc)."""
        return f"rerun+http://{HOST}:{self.grpc_port}/proxy"

    @property
    def page(self) -> str:
        """The page to open in a browser: the web viewer, connected to the run."""
        query = urllib.parse.urlencode({"url": self.url})
        return f"http://{HOST}:{self.web_port}/?{query}"

    @classmethod
    def start(
        cls,
        config_dir: Path,
        *,
        grpc_port: int = 0,
        web_port: int = 0,
        memory_limit: str = "2GiB",
        timeout_s: float = 30.0,
    ) -> ViewServer:
        """Start the server (0: a free port), wait until both ports listen.

        Raises RuntimeError naming the port or the exit code when it does not come up,
        and ImportError when rerun-sdk is not installed.
        """
        rerun_cli = require("rerun_cli", "view")  # the viewer binary ships in rerun-sdk
        grpc_port = grpc_port or free_tcp_port()
        rerun_web = free_tcp_port()
        for name, port in (("--view-port", web_port), ("gRPC", grpc_port)):
            if port and _listening(port):
                raise RuntimeError(f"the view's {name} port {HOST}:{port} is taken")
        config_dir.mkdir(parents=True, exist_ok=True)
        rerun_dir = config_dir / "rerun"
        rerun_dir.mkdir(exist_ok=True)
        (rerun_dir / "analytics.json").write_text(
            json.dumps(
                {
                    "analytics_enabled": False,
                    "analytics_id": "",
                    "metadata": {},
                    "config_file_path": str(rerun_dir / "analytics.json"),
                    "data_dir_path": str(rerun_dir / "analytics"),
                }
            )
        )
        env = dict(os.environ, XDG_CONFIG_HOME=str(config_dir), XDG_DATA_HOME=str(config_dir))
        binary = Path(str(rerun_cli.__file__)).parent / "rerun"
        cmd = [
            str(binary),
            "--serve-web",
            "--bind",
            HOST,
            "--port",
            str(grpc_port),
            "--web-viewer-port",
            str(rerun_web),
            "--server-memory-limit",
            memory_limit,
            "--hide-welcome-screen",
        ]
        log_file = (config_dir / "viewer.log").open("wb")
        # preexec_fn sets the death signal only (one prctl call, no lock taken)
        proc = subprocess.Popen(
            cmd,
            env=env,
            stdout=log_file,
            stderr=subprocess.STDOUT,
            preexec_fn=death_signal(),  # noqa: PLW1509
        )
        log_file.close()
        server = cls(grpc_port, rerun_web, proc)
        deadline = time.monotonic() + timeout_s
        while not (_listening(grpc_port) and _listening(rerun_web)):
            if proc.poll() is not None:
                raise RuntimeError(
                    f"the viewer exited with code {proc.returncode} before it listened "
                    f"(its log: {config_dir / 'viewer.log'})"
                )
            if time.monotonic() > deadline:
                server.stop()
                raise RuntimeError(
                    f"the viewer did not listen on {HOST}:{rerun_web} in {timeout_s} s"
                )
            time.sleep(0.05)
        try:
            server.proxy = OfflinePage(rerun_web, web_port).start()
        except OSError as exc:
            server.stop()
            raise RuntimeError(f"the view's --view-port {HOST}:{web_port}: {exc}") from exc
        log.info("view at %s (gRPC %s)", server.page, server.url)
        return server

    def stop(self) -> None:
        if self.proxy is not None:
            self.proxy.stop()
        terminate(self.process)

    def __enter__(self) -> ViewServer:
        return self

    def __exit__(
        self, t: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.stop()
