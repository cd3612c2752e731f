"""A loopback OpenAI-compatible chat-completions server that plays a script, for the LLM tests.

Each request to ``POST /v1/chat/completions`` consumes the next ``Reply`` of the script: an HTTP
error, a delay (to outlast the client's timeout) and/or a list of assistant messages returned as
``choices`` (trimmed to the request's ``n``). Requests are recorded for assertions. A request past
the end of the script gets HTTP 410, which the client does not retry.
"""

from __future__ import annotations

import json
import threading
import time
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer


@dataclass
class Reply:
    """One scripted response."""

    contents: list[str] = field(default_factory=list)
    """Assistant messages, one choice each (fewer than n exercises the client's fallback)."""
    status: int = 200
    """HTTP status; anything but 200 sends an OpenAI-style error body."""
    delay_s: float = 0.0
    """Sleep before answering."""
    headers: dict[str, str] = field(default_factory=dict)


@dataclass
class Request:
    """What the client sent."""

    path: str
    headers: dict[str, str]
    body: dict


class ChatServer:
    """``with ChatServer([Reply(...), ...]) as server:`` then point the client at ``server.url``."""

    def __init__(self, script: list[Reply]) -> None:
        self.script = list(script)
        self.requests: list[Request] = []
        self._lock = threading.Lock()
        self._httpd = ThreadingHTTPServer(("127.0.0.1", 0), self._handler())
        self._httpd.daemon_threads = True  # a handler still sleeping past a client timeout must not block exit
        self.url = f"http://127.0.0.1:{self._httpd.server_address[1]}/v1"
        self._thread = threading.Thread(target=self._httpd.serve_forever, daemon=True)

    def __enter__(self) -> ChatServer:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._httpd.shutdown()
        self._httpd.server_close()

    def _next(self, request: Request) -> Reply | None:
        with self._lock:
            self.requests.append(request)
            return self.script.pop(0) if self.script else None

    def _handler(self) -> type[BaseHTTPRequestHandler]:
        server = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, format: str, *args: object) -> None:  # noqa: A002 - stdlib signature
                pass  # keep pytest output clean

            def _send(self, status: int, payload: dict, headers: dict[str, str] | None = None) -> None:
                data = json.dumps(payload).encode()
                try:
                    self.send_response(status)
                    self.send_header("Content-Type", "application/json")
                    self.send_header("Content-Length", str(len(data)))
                    for key, value in (headers or {}).items():
                        self.send_header(key, value)
                    self.end_headers()
                    self.wfile.write(data)
                except (BrokenPipeError, ConnectionResetError):
                    pass  # the client gave up (timeout test)

            def do_POST(self) -> None:
                length = int(self.headers.get("Content-Length", 0))
                body = json.loads(self.rfile.read(length) or b"{}")
                reply = server._next(Request(self.path, dict(self.headers), body))
                if not self.path.endswith("/chat/completions"):
                    self._send(404, {"error": {"message": f"no route {self.path}"}})
                    return
                if reply is None:
                    self._send(410, {"error": {"message": "script exhausted"}})
                    return
                if reply.delay_s:
                    time.sleep(reply.delay_s)
                if reply.status != 200:
                    self._send(reply.status, {"error": {"message": f"scripted {reply.status}"}}, reply.headers)
                    return
                n = int(body.get("n", 1))
                choices = [
                    {"index": i, "message": {"role": "assistant", "content": c}, "finish_reason": "stop"}
                    for i, c in enumerate(reply.contents[:n])
                ]
                payload = {"id": "chatcmpl-test", "object": "chat.completion", "model": body.get("model"),
                           "choices": choices}  # fmt: skip
                self._send(200, payload, reply.headers)

        return Handler
