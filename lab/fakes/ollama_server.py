"""A small HTTP server that speaks the Ollama API, for tests and benches: no model, scripted answers.

No Ollama runs on the project's machines, so the real ``ollama`` client is tested against this server:
``/api/chat`` (streaming and not), ``/api/embed``, ``/api/tags``, ``/api/version``. Answers come from a
callable or a queue; without one the server answers with the smallest JSON that fits the request's
``format`` schema. Fault modes reproduce what a real server does on a bad day::

    ok                answer at once
    slow              wait ``delay_s`` before answering
    trickle           send the reply a few bytes at a time, ``trickle_s`` apart (even inside a line)
    http500           HTTP 500 with an Ollama error body
    invalid_json      an answer that is not JSON
    schema_violation  JSON that breaks the request's schema
    drop              close the connection without a reply
    refused           nothing listens on the port

Use it as a context manager; ``.host`` is what the client takes, ``.calls`` what it was asked.
"""

import contextlib
import hashlib
import itertools
import json
import math
import re
import socket
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any, Literal, get_args

Mode = Literal["ok", "slow", "trickle", "http500", "invalid_json", "schema_violation", "drop", "refused"]
MODES: tuple[str, ...] = get_args(Mode)
VERSION = "0.9.0"


@dataclass(frozen=True)
class Reply:
    """One scripted answer: its content (None: made from the request's schema) and, if set, its mode."""

    content: str | None = None
    mode: Mode | None = None


@dataclass(frozen=True)
class ChatCall:
    """What a client sent to /api/chat."""

    model: str
    messages: list[dict[str, Any]]
    format: Any
    stream: bool
    options: dict[str, Any]

    @property
    def system(self) -> str:
        return "\n".join(str(m.get("content", "")) for m in self.messages if m.get("role") == "system")

    @property
    def user(self) -> str:
        """The last user message."""
        users = [str(m.get("content", "")) for m in self.messages if m.get("role") == "user"]
        return users[-1] if users else ""


Answer = Callable[[ChatCall], "str | Reply"]


def example_for(schema: Any, defs: dict[str, Any] | None = None) -> Any:
    """The smallest value that fits a JSON schema (required properties only, first of any choice)."""
    if not isinstance(schema, dict):
        return None
    defs = {**(defs or {}), **schema.get("$defs", {})}
    if "$ref" in schema:
        return example_for(defs[str(schema["$ref"]).rsplit("/", 1)[-1]], defs)
    for key in ("anyOf", "oneOf"):
        if key in schema:
            options = [s for s in schema[key] if s.get("type") != "null"] or schema[key]
            return example_for(options[0], defs)
    if "enum" in schema:
        return schema["enum"][0]
    if "const" in schema:
        return schema["const"]
    kind = schema.get("type")
    if isinstance(kind, list):
        kind = next((k for k in kind if k != "null"), "null")
    if kind == "object":
        props = schema.get("properties", {})
        return {name: example_for(props[name], defs) for name in schema.get("required", [])}
    if kind == "array":
        return [example_for(schema.get("items", {}), defs) for _ in range(schema.get("minItems", 0))]
    if kind == "string":
        return "x" * int(schema.get("minLength", 0))
    if kind in ("number", "integer"):
        low = float(schema.get("minimum") or schema.get("exclusiveMinimum") or 0)
        return low if kind == "number" else math.ceil(low)
    if kind == "boolean":
        return False
    return None


def violating(schema: Any) -> Any:
    """JSON that parses but breaks ``schema``: its first required property has the wrong type."""
    value = example_for(schema)
    if not isinstance(value, dict) or not value:
        return [] if isinstance(value, dict) else {"unexpected": True}
    first = next(iter(value))
    value[first] = 12345 if isinstance(value[first], str) else "not the expected type"
    return value


def embedding(text: str, dim: int) -> list[float]:
    """A deterministic unit vector: hashed words and word pairs, so shared words mean nearby vectors."""
    words = re.findall(r"[a-z0-9]+", text.lower())
    vec = [0.0] * dim
    for token in [*words, *(f"{a} {b}" for a, b in itertools.pairwise(words))]:
        digest = hashlib.blake2b(token.encode(), digest_size=8).digest()
        index = int.from_bytes(digest[:4], "little") % dim
        vec[index] += 1.0 if digest[4] & 1 else -1.0
    norm = math.sqrt(sum(v * v for v in vec))
    if norm == 0.0:
        vec[0], norm = 1.0, 1.0
    return [v / norm for v in vec]


@dataclass
class _State:
    mode: Mode
    delay_s: float
    trickle_s: float
    models: tuple[str, ...]
    embed_dim: int
    answer: Answer | None
    queue: deque[str | Reply]
    calls: list[ChatCall] = field(default_factory=list)
    embed_calls: list[list[str]] = field(default_factory=list)
    stop: threading.Event = field(default_factory=threading.Event)
    lock: threading.Lock = field(default_factory=threading.Lock)


class _Handler(BaseHTTPRequestHandler):
    server_version = "FakeOllama"
    protocol_version = "HTTP/1.0"  # replies end when the connection closes: no framing to get right
    state: _State

    def log_message(self, format: str, *args: Any) -> None:
        return  # a test server stays quiet

    # -- plumbing --

    def _body(self) -> dict[str, Any]:
        length = int(self.headers.get("Content-Length") or 0)
        raw = self.rfile.read(length) if length else b"{}"
        try:
            value = json.loads(raw)
        except json.JSONDecodeError:
            return {}
        return value if isinstance(value, dict) else {}

    def _send(self, status: int, body: bytes, content_type: str = "application/json", trickle: bool = False) -> None:
        self.send_response(status)
        self.send_header("Content-Type", content_type)
        if not trickle:
            self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        if not trickle:
            self.wfile.write(body)
            return
        for start in range(0, len(body), 8):
            if self.state.stop.wait(self.state.trickle_s):
                return
            try:
                self.wfile.write(body[start:start + 8])
                self.wfile.flush()
            except OSError:
                return  # the client gave up: that is what a trickle test wants

    def _json(self, status: int, value: Any) -> None:
        self._send(status, json.dumps(value).encode())

    # -- routes --

    def do_GET(self) -> None:
        if self.path == "/api/version":
            self._json(200, {"version": VERSION})
        elif self.path == "/api/tags":
            now = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
            models = [{"name": m, "model": m, "modified_at": now, "size": 0,
                       "digest": hashlib.sha256(m.encode()).hexdigest(),
                       "details": {"format": "gguf", "family": m.split(":")[0]}} for m in self.state.models]
            self._json(200, {"models": models})
        elif self.path in ("/", ""):
            self._send(200, b"Ollama is running", "text/plain")
        else:
            self._json(404, {"error": f"no route {self.path}"})

    def do_HEAD(self) -> None:
        self._send(200, b"")

    def do_POST(self) -> None:
        body = self._body()
        if self.path == "/api/chat":
            self._chat(body)
        elif self.path == "/api/embed":
            self._embed(body)
        else:
            self._json(404, {"error": f"no route {self.path}"})

    def _model_known(self, model: str) -> bool:
        if model in self.state.models or f"{model}:latest" in self.state.models:
            return True
        self._json(404, {"error": f"model '{model}' not found"})
        return False

    def _embed(self, body: dict[str, Any]) -> None:
        model = str(body.get("model", ""))
        if not self._model_known(model):
            return
        raw = body.get("input", [])
        texts = [raw] if isinstance(raw, str) else [str(t) for t in raw]
        with self.state.lock:
            self.state.embed_calls.append(texts)
            mode = self.state.mode
        if mode == "http500":
            self._json(500, {"error": "embedding runner crashed"})
            return
        if mode == "slow" and self.state.stop.wait(self.state.delay_s):
            return
        self._json(200, {"model": model, "embeddings": [embedding(t, self.state.embed_dim) for t in texts]})

    def _chat(self, body: dict[str, Any]) -> None:
        call = ChatCall(model=str(body.get("model", "")), messages=list(body.get("messages") or []),
                        format=body.get("format"), stream=bool(body.get("stream", True)),
                        options=dict(body.get("options") or {}))
        with self.state.lock:
            self.state.calls.append(call)
        if not self._model_known(call.model):
            return  # before the script: an unknown model uses up no scripted answer
        with self.state.lock:
            scripted: str | Reply | None = self.state.queue.popleft() if self.state.queue else None
            answer = self.state.answer
            mode = self.state.mode
        if scripted is None and answer is not None:
            scripted = answer(call)
        reply = scripted if isinstance(scripted, Reply) else Reply(content=scripted)
        mode = reply.mode or mode
        if mode == "drop":
            self.close_connection = True
            self.connection.shutdown(socket.SHUT_RDWR)
            return
        if mode == "http500":
            self._json(500, {"error": "llama runner process has terminated: exit status 2"})
            return
        if mode == "slow" and self.state.stop.wait(self.state.delay_s):
            return
        if mode == "invalid_json":
            content = "Sure! Here is the answer you asked for: {not json"
        elif mode == "schema_violation":
            content = json.dumps(violating(call.format))
        elif reply.content is not None:
            content = reply.content
        else:
            content = json.dumps(example_for(call.format) if isinstance(call.format, dict) else {})
        self._send(200, self._chat_body(call, content), "application/x-ndjson" if call.stream else "application/json",
                   trickle=mode == "trickle")

    def _chat_body(self, call: ChatCall, content: str) -> bytes:
        created = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())

        def part(text: str, done: bool) -> dict[str, Any]:
            out: dict[str, Any] = {"model": call.model, "created_at": created,
                                   "message": {"role": "assistant", "content": text}, "done": done}
            if done:
                out.update(done_reason="stop", total_duration=1, eval_count=len(content) // 4 + 1)
            return out

        if not call.stream:
            return json.dumps(part(content, True)).encode()
        pieces = [content[i:i + 12] for i in range(0, len(content), 12)]
        lines = [json.dumps(part(p, False)) for p in pieces] + [json.dumps(part("", True))]
        return ("\n".join(lines) + "\n").encode()


class _Server(ThreadingHTTPServer):
    daemon_threads = True
    block_on_close = False
    allow_reuse_address = True


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        port: int = sock.getsockname()[1]
        return port


class OllamaServer:
    """The fake Ollama on 127.0.0.1; ``with OllamaServer(...) as server: Client(host=server.host)``."""

    def __init__(
        self,
        answers: Answer | Iterable[str | Reply] | None = None,
        *,
        mode: Mode = "ok",
        delay_s: float = 5.0,
        trickle_s: float = 0.05,
        models: Iterable[str] = ("gemma3:4b", "gemma3:27b", "nomic-embed-text:latest"),
        embed_dim: int = 768,
    ) -> None:
        if mode not in MODES:
            raise ValueError(f"unknown mode {mode!r}; known: {', '.join(MODES)}")
        answer = answers if callable(answers) else None
        scripted: deque[str | Reply] = deque() if answers is None or callable(answers) else deque(answers)
        self._state = _State(mode=mode, delay_s=delay_s, trickle_s=trickle_s, models=tuple(models),
                             embed_dim=embed_dim, answer=answer, queue=scripted)
        self._server: _Server | None = None
        self._thread: threading.Thread | None = None
        self.port = _free_port()

    @property
    def host(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    @property
    def calls(self) -> list[ChatCall]:
        with self._state.lock:
            return list(self._state.calls)

    @property
    def embed_calls(self) -> list[list[str]]:
        with self._state.lock:
            return list(self._state.embed_calls)

    @property
    def mode(self) -> Mode:
        return self._state.mode

    @mode.setter
    def mode(self, mode: Mode) -> None:
        if mode not in MODES:
            raise ValueError(f"unknown mode {mode!r}; known: {', '.join(MODES)}")
        was = self._state.mode
        self._state.mode = mode
        if mode == "refused" and self._server is not None:
            self._close()
        elif was == "refused" and self._thread is not None and self._server is None:
            self._open()

    def script(self, *answers: str | Reply) -> None:
        """Queue more answers; they are used before the callable or the schema's example."""
        with self._state.lock:
            self._state.queue.extend(answers)

    def start(self) -> "OllamaServer":
        self._state.stop.clear()
        self._thread = threading.current_thread()  # marks the server as started, even while refusing
        if self._state.mode != "refused":
            self._open()
        return self

    def _open(self) -> None:
        handler = type("Handler", (_Handler,), {"state": self._state})
        self._server = _Server(("127.0.0.1", self.port), handler)
        threading.Thread(target=self._server.serve_forever, kwargs={"poll_interval": 0.05},
                         name="fake-ollama", daemon=True).start()

    def _close(self) -> None:
        server, self._server = self._server, None
        if server is not None:
            server.shutdown()
            server.server_close()

    def stop(self) -> None:
        self._state.stop.set()  # wakes slow and trickling handlers
        self._close()
        self._thread = None

    def __enter__(self) -> "OllamaServer":
        return self.start()

    def __exit__(self, *_: object) -> None:
        self.stop()


def main(argv: list[str] | None = None) -> None:
    """`python -m aura.lab.fakes.ollama_server [--port N] [--mode MODE]`: serve until interrupted, answering
    each chat with the smallest JSON that fits its schema (point `OLLAMA_HOST` at the address it prints)."""
    import argparse

    parser = argparse.ArgumentParser(prog="python -m aura.lab.fakes.ollama_server", description=main.__doc__)
    parser.add_argument("--port", type=int, default=0, help="the port on 127.0.0.1 (default: a free one)")
    parser.add_argument("--mode", choices=MODES, default="ok", help="how the server misbehaves")
    args = parser.parse_args(argv)
    server = OllamaServer(mode=args.mode)
    if args.port:
        server.port = args.port
    with server:
        print(server.host, flush=True)
        with contextlib.suppress(KeyboardInterrupt):
            threading.Event().wait()


if __name__ == "__main__":
    main()
