"""The HTTP side of ``bt_ros web``: the standard library's ThreadingHTTPServer, read-only.

Why the standard library: the page needs four files, a JSON endpoint or two and one
Server-Sent Events stream (a long GET that the server writes to); that is a few dozen
lines over ``http.server``, with nothing to install, nothing to keep up to date and no
event loop to share with rclpy's. SSE rather than WebSocket: the stream only goes one
way, browsers reconnect by themselves, and it needs no handshake code.

What it guards against: it answers GET and HEAD only (others get 501 from
``http.server``); it serves a fixed set of files by name (no path reaches the file
system, so no traversal); it refuses a Host header that is not its own address (DNS
rebinding) unless it was bound to another interface on purpose; it holds at most
MAX_CONNECTIONS connections and MAX_STREAMS event streams (503 past that); a request
line or header longer than ``http.server``'s limits is refused; every response carries
a strict Content-Security-Policy (scripts from the page's own origin only, nothing
inline) and no data is ever interpolated into HTML: the page builds its DOM with
textContent.
"""
from __future__ import annotations

import json
import os
import signal
import socket
import sys
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any, Callable
from urllib.parse import parse_qs

from bt_ros.web.hub import Hub

STATIC_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)), "static")
#: URL path -> (file in static/, content type). Nothing else is served from disk.
FILES = {
    "/": ("index.html", "text/html; charset=utf-8"),
    "/index.html": ("index.html", "text/html; charset=utf-8"),
    "/app.js": ("app.js", "text/javascript; charset=utf-8"),
    "/style.css": ("style.css", "text/css; charset=utf-8"),
}
CSP = ("default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' data:; connect-src 'self'; "
       "base-uri 'none'; form-action 'none'; frame-ancestors 'none'")
SECURITY_HEADERS = {
    "Content-Security-Policy": CSP,
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "no-referrer",
    "X-Frame-Options": "DENY",
    "Cross-Origin-Resource-Policy": "same-origin",
    "Cache-Control": "no-store",
}
MAX_CONNECTIONS = 64
MAX_STREAMS = 16
#: Seconds between keep-alive comments on an idle event stream (a gone page is noticed then).
KEEPALIVE = 10.0
#: Seconds a plain request may take to arrive.
REQUEST_TIMEOUT = 10.0
LOCAL_HOSTS = ("127.0.0.1", "localhost", "::1", "[::1]")

#: ``api(query)`` -> a JSON-ready answer; raises ValueError for a bad query (400).
Api = Callable[[dict[str, str]], Any]


class Server(ThreadingHTTPServer):
    """ThreadingHTTPServer with a bound on connections and the view's state attached."""

    daemon_threads = True
    allow_reuse_address = True

    def __init__(self, address: tuple[str, int], hub: Hub, apis: dict[str, Api], config: dict[str, Any],
                 open_host: bool) -> None:
        self.hub = hub
        self.apis = apis
        self.config = config
        self.open_host = open_host
        self.files = {path: (_read(name), ctype) for path, (name, ctype) in FILES.items()}
        self._slots = threading.BoundedSemaphore(MAX_CONNECTIONS)
        self.stopping = threading.Event()
        family = socket.AF_INET6 if ":" in address[0] else socket.AF_INET
        self.address_family = family
        super().__init__(address, Handler)

    def process_request(self, request: Any, client_address: Any) -> None:
        if not self._slots.acquire(blocking=False):
            try:
                request.sendall(b"HTTP/1.1 503 Service Unavailable\r\nContent-Length: 0\r\nConnection: close\r\n\r\n")
            except OSError:
                pass
            self.shutdown_request(request)
            return
        try:
            super().process_request(request, client_address)
        except Exception:
            self._slots.release()
            raise

    def process_request_thread(self, request: Any, client_address: Any) -> None:
        try:
            super().process_request_thread(request, client_address)
        finally:
            self._slots.release()

    @property
    def url(self) -> str:
        host, port = str(self.server_address[0]), self.server_address[1]
        shown = "127.0.0.1" if host in ("0.0.0.0", "") else (f"[{host}]" if ":" in host else host)
        return f"http://{shown}:{port}/"


def _read(name: str) -> bytes:
    with open(os.path.join(STATIC_DIR, name), "rb") as f:
        return f.read()


class Handler(BaseHTTPRequestHandler):
    server: Server
    protocol_version = "HTTP/1.1"
    timeout = REQUEST_TIMEOUT  # per socket operation: a client that sends nothing is dropped
    server_version = "bt_ros-web"
    sys_version = ""

    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002 - http.server's name
        pass  # quiet: the terminal shows the address and errors only

    def _host_ok(self) -> bool:
        if self.server.open_host:
            return True
        host = (self.headers.get("Host") or "").strip()
        name = host.rsplit(":", 1)[0] if not host.endswith("]") else host
        return name in LOCAL_HOSTS

    def _send(self, code: int, body: bytes, ctype: str = "text/plain; charset=utf-8") -> None:
        self.send_response(code)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        for key, value in SECURITY_HEADERS.items():
            self.send_header(key, value)
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(body)

    def _json(self, value: Any, code: int = 200) -> None:
        self._send(code, json.dumps(value, ensure_ascii=False, allow_nan=False).encode("utf-8"),
                   "application/json; charset=utf-8")

    def do_HEAD(self) -> None:  # noqa: N802 - http.server's name
        self.do_GET()

    def do_GET(self) -> None:  # noqa: N802 - http.server's name
        if not self._host_ok():
            self._send(421, b"wrong Host header (bt_ros web answers to its own address only)\n")
            return
        path, _, query_text = self.path.partition("?")  # the request target as sent: no URL resolution at all
        query_text = query_text.partition("#")[0]
        if path in self.server.files:
            body, ctype = self.server.files[path]
            self._send(200, body, ctype)
            return
        try:
            query = {k: v[0] for k, v in parse_qs(query_text, max_num_fields=20).items()}
        except ValueError:
            self._send(400, b"bad query\n")
            return
        if path == "/favicon.ico":
            self._send(204, b"")
        elif path == "/api/config":
            self._json(self.server.config)
        elif path == "/events":
            self._stream(query.get("executor"))
        elif path.startswith("/api/") and path[5:] in self.server.apis:
            try:
                answer = self.server.apis[path[5:]](query)
            except (ValueError, KeyError) as exc:
                self._json({"error": str(exc)[:500]}, 400)
                return
            self._json(answer)
        else:
            self._send(404, b"not found\n")

    def _stream(self, executor: str | None) -> None:
        """Server-Sent Events: the fleet, and the chosen executor's snapshots and reports, as they change."""
        if self.command == "HEAD":
            self._send(200, b"", "text/event-stream")
            return
        client = self.server.hub.join(executor)
        if client is None:
            self._send(503, b"too many open views\n")
            return
        try:
            self.send_response(200)
            self.send_header("Content-Type", "text/event-stream; charset=utf-8")
            for key, value in SECURITY_HEADERS.items():
                self.send_header(key, value)
            self.send_header("Connection", "close")
            self.end_headers()
            self.close_connection = True
            self.wfile.write(b"retry: 1000\n\n")
            self.wfile.flush()
            while not self.server.stopping.is_set() and not client.closed:
                events = client.take(KEEPALIVE)
                if not events:
                    self.wfile.write(b": keep-alive\n\n")
                for kind, _name, data in events:
                    lines = "".join(f"data: {line}\n" for line in data.split("\n"))
                    self.wfile.write(f"event: {kind}\n{lines}\n".encode("utf-8", "backslashreplace"))
                self.wfile.flush()
        except OSError:  # the page went away (broken pipe, reset, timeout)
            pass
        finally:
            self.server.hub.leave(client)


def make_server(host: str, port: int, hub: Hub, apis: dict[str, Api], config: dict[str, Any]) -> Server:
    return Server((host, port), hub, apis, config, open_host=host not in LOCAL_HOSTS)


def first_line(server: Server, host: str, what: str) -> str:
    """The line printed first: the address, and a warning when it is not this machine only."""
    if host in LOCAL_HOSTS:
        return f"bt_ros web: {what} at {server.url} (this machine only; Ctrl-C stops)"
    return (f"bt_ros web: listening on {host}:{server.server_address[1]}, reachable from other machines "
            f"(--host {host}); {what} at {server.url} (read-only; Ctrl-C stops)")


def serve(server: Server, until: Callable[[], bool] | None = None) -> None:
    """Serve until SIGINT/SIGTERM (or ``until()``), then stop the streams and the server."""
    stop = threading.Event()
    previous = {}

    def on_signal(signum: int, frame: Any) -> None:
        stop.set()

    for s in (signal.SIGINT, signal.SIGTERM):
        try:
            previous[s] = signal.signal(s, on_signal)
        except ValueError:  # not the main thread
            break
    thread = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.2}, daemon=True)
    thread.start()
    try:
        while not stop.is_set() and not (until is not None and until()):
            stop.wait(0.2)
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        server.stopping.set()
        server.hub.close()
        server.shutdown()
        server.server_close()
        thread.join(timeout=2.0)


def run_web(targets: list[str] | None = None, port: int = 8080, host: str = "127.0.0.1",
            replay: str | None = None, out: Any = None, ready: Callable[[Server], None] | None = None,
            until: Callable[[], bool] | None = None) -> int:
    """``bt_ros web``: the live view of running executors, or ``--replay FILE``; exit status."""
    out = out or sys.stdout
    hub = Hub(MAX_STREAMS)
    apis: dict[str, Api] = {}
    feed: Any = None
    recording: Any = None
    if replay is not None:
        from bt_ros.web.replay import ReplayApi

        try:
            recording = ReplayApi.open(replay)
        except (OSError, ValueError) as exc:
            print(f"bt_ros web: cannot replay {replay}: {exc}", file=sys.stderr)
            return 2
        apis.update(recording.apis())
        config: dict[str, Any] = {"mode": "replay", "file": os.path.basename(replay)}
    else:
        config = {"mode": "live", "targets": targets or []}
    try:
        server = make_server(host, port, hub, apis, config)
    except OSError as exc:
        print(f"bt_ros web: cannot listen on {host}:{port}: {exc.strerror or exc}", file=sys.stderr)
        if recording is not None:
            recording.close()
        return 2
    try:
        if replay is None:
            try:
                from bt_ros.ros.web_feed import WebFeed
            except ImportError as exc:
                print(f"bt_ros web: the live view needs rclpy ({exc}); install bt_ros[ros] or source ROS 2 Jazzy "
                      "(--replay works without it)", file=sys.stderr)
                return 2
            feed = WebFeed(hub, targets).start()
            apis["fleet"] = lambda query: feed.fleet()
        what = f"replay of {replay}" if replay else "live view of " + (", ".join(targets) if targets else "every executor")
        print(first_line(server, host, what), file=out, flush=True)
        if ready is not None:
            ready(server)
        serve(server, until)
    finally:
        server.server_close()  # (again, after serve(): closing twice is harmless)
        if feed is not None:
            feed.close()
        if recording is not None:
            recording.close()
    return 0



class Background:
    """The live view served from threads of another command (``bt_ros demo --web``).

    ``port`` taken: a free one is used instead (the address is in ``url``).
    """

    def __init__(self, targets: list[str], host: str = "127.0.0.1", port: int = 8080) -> None:
        from bt_ros.ros.web_feed import WebFeed

        hub = Hub(MAX_STREAMS)
        try:
            self.server = make_server(host, port, hub, {}, {"mode": "live", "targets": targets})
        except OSError:
            self.server = make_server(host, 0, hub, {}, {"mode": "live", "targets": targets})
        self.feed = WebFeed(hub, targets).start()
        self.server.apis["fleet"] = lambda query: self.feed.fleet()
        self._thread = threading.Thread(target=self.server.serve_forever, kwargs={"poll_interval": 0.2},
                                        name="bt_ros_web", daemon=True)
        self._thread.start()
        first = targets[0] if targets else ""
        self.url = self.server.url + (f"?executor={first}" if first else "")

    def close(self) -> None:
        self.server.stopping.set()
        self.server.hub.close()
        self.server.shutdown()
        self.server.server_close()
        self._thread.join(timeout=2.0)
        self.feed.close()
