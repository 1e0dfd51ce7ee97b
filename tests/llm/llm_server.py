"""A local HTTP server speaking the OpenAI chat-completions and Anthropic messages wire
protocols, with scripted failures, for testing the real SDKs without a network."""

from __future__ import annotations

import json
import threading
import time
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer


@dataclass
class Scripted:
    status: int = 200
    reply: str = ""
    delay_s: float = 0.0


@dataclass
class Request:
    path: str
    headers: dict
    body: dict


@dataclass
class FakeLLMServer:
    """``script``: what the next requests get, in order; afterwards every request gets
    ``default_reply`` with status 200."""

    default_reply: str = ""
    script: list[Scripted] = field(default_factory=list)
    requests: list[Request] = field(default_factory=list)

    def __enter__(self) -> FakeLLMServer:
        server = self

        class Handler(BaseHTTPRequestHandler):
            def do_POST(self):  # noqa: N802 (http.server's name)
                body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
                server.requests.append(Request(self.path, {k.lower(): v for k, v in self.headers.items()}, body))
                step = server.script.pop(0) if server.script else Scripted(reply=server.default_reply)
                time.sleep(step.delay_s)
                payload = _success(self.path, body, step.reply) if step.status == 200 else _error(self.path, step.status)
                try:
                    self.send_response(step.status)
                    self.send_header("Content-Type", "application/json")
                    self.send_header("retry-after-ms", "1")
                    data = json.dumps(payload).encode()
                    self.send_header("Content-Length", str(len(data)))
                    self.end_headers()
                    self.wfile.write(data)
                except (BrokenPipeError, ConnectionResetError):
                    pass  # the client timed out and left

            def log_message(self, *args):
                pass

        self._httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self._httpd.daemon_threads = True
        threading.Thread(target=self._httpd.serve_forever, daemon=True).start()
        return self

    def __exit__(self, *exc) -> None:
        self._httpd.shutdown()
        self._httpd.server_close()

    @property
    def url(self) -> str:
        host, port = self._httpd.server_address[:2]
        return f"http://{host}:{port}"


def _success(path: str, request: dict, reply: str) -> dict:
    if path.endswith("/chat/completions"):
        return {"id": "chatcmpl-1", "object": "chat.completion", "created": 1_700_000_000, "model": request["model"],
                "choices": [{"index": 0, "message": {"role": "assistant", "content": reply},
                             "finish_reason": "stop", "logprobs": None}],
                "usage": {"prompt_tokens": 10, "completion_tokens": 10, "total_tokens": 20}}
    return {"id": "msg_1", "type": "message", "role": "assistant", "model": request["model"],
            "content": [{"type": "text", "text": reply}], "stop_reason": "end_turn", "stop_sequence": None,
            "usage": {"input_tokens": 10, "output_tokens": 10}}


def _error(path: str, status: int) -> dict:
    message = {429: "rate limit reached", 500: "internal error", 401: "invalid key"}.get(status, "error")
    if path.endswith("/chat/completions"):
        return {"error": {"message": message, "type": "server_error", "code": status}}
    kind = {429: "rate_limit_error", 500: "api_error", 401: "authentication_error"}.get(status, "api_error")
    return {"type": "error", "error": {"type": kind, "message": message}}
