"""`aura console` on the bus and on the web: what the bus says in, the pilot's clicks out, a page per browser.

The console owns nothing. It reads the keys `aura operator` reads (``<root>/dialog/**``, agent_b's history of
the sessions opened before it started) and, for the pictures and the lesson, ``<root>/anomaly``,
``<root>/characterisation``, ``<root>/diagnosis`` and memory's acknowledgements; it publishes what the pilot
clicks on ``<root>/dialog/<session>/operator`` and ``<root>/detector/control``, sent again until the agent
answers. A page is served by the standard library's HTTP server and kept up to date by Server-Sent Events, so
every page, and every other client, shows what the bus holds.
"""

import itertools
import json
import logging
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

import zenoh

from aura.common.bus import Bus, Inbox, Message, open_bus
from aura.common.commands import Local, Nominal, Problem, parse, to_control, to_turn
from aura.common.config import BusConfig
from aura.common.logs import Throttled
from aura.common.schemas import (
    Anomaly,
    Characterisation,
    Diagnosis,
    DiagnosisAck,
    DialogTurn,
    PayloadError,
    decode,
)
from aura.common.service import run_loop
from aura.common.sessions import Unanswered
from aura.common.taxonomy import Taxonomy, load_taxonomy
from aura.services.console.config import ConsoleSettings
from aura.services.console.state import ConsoleState, session_item
from aura.services.console.view import Fragments, changes, page

log = logging.getLogger("aura.console")
SERVICE = "console"
MAX_BODY = 16_384  # bytes of a page's request: one typed line
KEEPALIVE = 15.0  # seconds between comments on an idle event stream, so that a dead page is noticed


class Console:
    """The state every page shows, behind one lock; the bus loop changes it, the HTTP threads read it."""

    def __init__(self, bus: Bus, settings: ConsoleSettings, taxonomy: Taxonomy, stop: threading.Event) -> None:
        self.bus = bus
        self.keys = bus.keys
        self.settings = settings
        self.stop = stop
        self.state = ConsoleState(taxonomy, keep=settings.anomalies)
        self.fragments = Fragments()
        self.changed = threading.Condition()
        self.pending = Unanswered(every=settings.resend_every, slow=settings.slow_after)
        self._seq: Iterator[int] = itertools.count(int(time.time() * 1000) % 1_000_000_000)
        self._warn = Throttled(log)

    # --- the bus -----------------------------------------------------------------------------------------

    def handle(self, message: Message) -> None:
        try:
            self._handle(message)
        except PayloadError as exc:
            self._warn.warning(f"payload:{message.tag}", "ignored a payload on %s: %s", message.key, exc)

    def _handle(self, message: Message) -> None:
        tag = message.tag
        if tag == "dialog" and message.key.endswith("/history"):
            return  # another client's query, not a turn
        if tag == "dialog":
            turn = decode(message.payload, DialogTurn)
            late = turn.turn > 0 and not self.state.sessions.ordered(turn.session)
            self._apply(lambda: self.state.on_turn(turn))
            if late:  # a session opened before we started, or while we were away: the rest of it
                self.fetch_history(turn.session)
        elif tag == "anomaly":
            anomaly = decode(message.payload, Anomaly)
            self._apply(lambda: self.state.on_anomaly(anomaly))
        elif tag == "characterisation":
            c = decode(message.payload, Characterisation)
            self._apply(lambda: self.state.on_characterisation(c))
        elif tag == "diagnosis":
            d = decode(message.payload, Diagnosis)
            self._apply(lambda: self.state.on_diagnosis(d))
        elif tag == "ack":
            ack = decode(message.payload, DiagnosisAck)
            session = self.keys.session_of(message.key) or ack.session
            self._apply(lambda: self.state.on_ack(ack, session))
        elif tag == "health":
            service = message.key.rsplit("/", 1)[-1]
            up = message.payload == b"up"
            self._apply(lambda: self.state.on_health(service, up))

    def _apply(self, change: Any) -> None:
        with self.changed:
            if change():
                self.changed.notify_all()

    def fetch_history(self, session: str | None = None) -> int:
        """agent_b's turns (of one session, or of all it shows a client starting up); how many were new."""
        key = self.keys.dialog_history(session) if session else self.keys.dialog_history_all
        turns = []
        for answer in self.bus.session.get(key, timeout=self.settings.history_timeout,
                                           consolidation=zenoh.ConsolidationMode.NONE):
            if answer.ok is None:
                continue
            try:
                turns.append(decode(answer.ok.payload.to_bytes(), DialogTurn))
            except PayloadError as exc:
                self._warn.warning("history", "ignored a history payload: %s", exc)
        new = 0
        with self.changed:
            for turn in sorted(turns, key=lambda t: (t.session, t.turn)):
                new += self.state.on_turn(turn)
            if new:
                self.changed.notify_all()
        return new

    def tick(self, now: float) -> None:
        with self.changed:
            resend, slow = self.pending.due(self.state.sessions, now)
            for turn in resend:
                self.bus.put(self.keys.dialog_operator(turn.session), turn)
            for turn in slow:
                self.state.notice(session_item(turn.session), f"Agent B has not answered the {turn.kind} sent "
                                  f"{self.pending.slow:g} s ago: is agent_b up? It is still being sent.")
            if slow:
                self.changed.notify_all()

    # --- a page ------------------------------------------------------------------------------------------

    def act(self, line: str, session: str | None) -> tuple[HTTPStatus, str]:
        """One line from a page, as `aura operator` reads it; the status and a sentence for the page."""
        with self.changed:
            sessions = self.state.sessions
            known = session if session and sessions.ordered(session) else None
            last = sessions.last_agent(known) if known else None
            command = parse(line, self.state.taxonomy, last.check if last else None,
                            sessions.learned_labels(self.state.taxonomy.labels))
            if isinstance(command, Problem):
                return HTTPStatus.BAD_REQUEST, command.message
            if isinstance(command, Nominal):
                t = sessions.vehicle_time(known) if known else 0.0
                self.bus.put(self.keys.detector_control,
                             to_control(command, t=t, seq=next(self._seq), vehicle=self.bus.vehicle))
                return HTTPStatus.OK, f"told the detector: nominal {'on' if command.on else 'off'}"
            if isinstance(command, Local):
                return HTTPStatus.BAD_REQUEST, "pick a session on the left; that command is for aura operator"
            if known is None:
                return HTTPStatus.BAD_REQUEST, "no session is shown: pick one on the left"
            if not sessions.is_open(known):
                return HTTPStatus.CONFLICT, f"session {known} is concluded"
            turn = to_turn(command, known, turn=sessions.next_turn(known), t=sessions.vehicle_time(known),
                           seq=next(self._seq), vehicle=self.bus.vehicle)
            self.bus.put(self.keys.dialog_operator(known), turn)
            self.pending.add(turn, time.monotonic())
            return HTTPStatus.OK, f"sent: {turn.text}; Agent B's answer comes on the page"

    def snapshot(self) -> dict[str, Any]:
        with self.changed:
            return self.fragments.snapshot(self.state)

    def next_snapshot(self, revision: int, timeout: float) -> dict[str, Any]:
        """The state once it moved past ``revision`` (or as it is after ``timeout`` s, or at stop)."""
        with self.changed:
            self.changed.wait_for(lambda: self.state.revision != revision or self.stop.is_set(), timeout)
            return self.fragments.snapshot(self.state)

    def wake(self) -> None:
        with self.changed:
            self.changed.notify_all()


def handler_for(console: Console) -> type[BaseHTTPRequestHandler]:
    body = page().encode()

    class Handler(BaseHTTPRequestHandler):
        protocol_version = "HTTP/1.1"
        server_version = "aura-console"

        def log_message(self, format: str, *args: Any) -> None:
            log.debug("%s %s", self.address_string(), format % args)

        def _send(self, status: HTTPStatus, data: bytes, kind: str) -> None:
            self.send_response(status)
            self.send_header("Content-Type", kind)
            self.send_header("Content-Length", str(len(data)))
            self.send_header("Cache-Control", "no-store")
            self.end_headers()
            self.wfile.write(data)

        def _json(self, status: HTTPStatus, obj: object) -> None:
            self._send(status, json.dumps(obj).encode(), "application/json")

        def do_GET(self) -> None:
            path = self.path.split("?", 1)[0]
            if path == "/":
                self._send(HTTPStatus.OK, body, "text/html; charset=utf-8")
            elif path == "/events":
                self._events()
            elif path == "/state":
                self._json(HTTPStatus.OK, console.snapshot())
            else:
                self._json(HTTPStatus.NOT_FOUND, {"message": f"no page {path}"})

        def do_POST(self) -> None:
            if self.path != "/act":
                self._json(HTTPStatus.NOT_FOUND, {"message": f"no action {self.path}"})
                return
            refused = self._foreign()
            if refused:
                self.close_connection = True
                self._json(HTTPStatus.FORBIDDEN, {"message": refused})
                return
            try:
                length = int(self.headers.get("Content-Length", "0"))
                if not 0 < length <= MAX_BODY:
                    raise ValueError(f"a request of {length} bytes (at most {MAX_BODY})")
                request = json.loads(self.rfile.read(length))
                line, session = request.get("line"), request.get("session")
                if not isinstance(line, str) or not (session is None or isinstance(session, str)):
                    raise ValueError("a request is {'line': TEXT, 'session': ID or null}")
            except (ValueError, AttributeError) as exc:
                self.close_connection = True
                self._json(HTTPStatus.BAD_REQUEST, {"message": f"bad request: {exc}"})
                return
            status, message = console.act(line, session)
            self._json(status, {"message": message})

        def _foreign(self) -> str | None:
            """Why a request is refused as not the console's own page's, if it is: another site open in the
            pilot's browser may post to this port, but cannot send JSON without asking, nor its own origin."""
            if self.headers.get_content_type() != "application/json":
                return "the console takes JSON (Content-Type: application/json)"
            origin = self.headers.get("Origin")
            if origin is not None and origin.split("://", 1)[-1] != self.headers.get("Host"):
                return f"a request from another page ({origin}) is refused"
            return None

        def _events(self) -> None:
            self.send_response(HTTPStatus.OK)
            self.send_header("Content-Type", "text/event-stream")
            self.send_header("Cache-Control", "no-store")
            self.end_headers()
            self.close_connection = True
            sent: dict[str, str] = {}
            revision = -1
            try:
                while not console.stop.is_set():
                    now = console.next_snapshot(revision, KEEPALIVE)
                    if now["revision"] == revision:
                        self.wfile.write(b": idle\n\n")
                    else:
                        message = changes(sent, now)
                        message["reset"] = revision < 0  # a page reconnecting drops what it held before
                        sent, revision = dict(now["fragments"]), now["revision"]
                        self.wfile.write(b"data: " + json.dumps(message).encode() + b"\n\n")
                    self.wfile.flush()
            except ConnectionError:
                return  # the page went away

    return Handler


def bind(host: str, port: int) -> ThreadingHTTPServer:
    """The page's socket, bound before the bus opens: a port in use is said at once, and a page asking while
    the console starts waits in the socket's backlog."""
    server = ThreadingHTTPServer((host, port), BaseHTTPRequestHandler, bind_and_activate=False)
    try:
        server.server_bind()
        server.server_activate()
    except OSError:
        server.server_close()
        raise
    server.daemon_threads = True
    return server


@contextmanager
def web(server: ThreadingHTTPServer, console: Console) -> Iterator[None]:
    server.RequestHandlerClass = handler_for(console)
    thread = threading.Thread(target=server.serve_forever, name="console-http", daemon=True)
    thread.start()
    try:
        yield
    finally:
        console.wake()
        server.shutdown()
        server.server_close()


def serve(settings: ConsoleSettings, bus_config: BusConfig, stop: threading.Event,
          ready: threading.Event | None = None) -> None:
    server = bind(settings.host, settings.port)
    host, port = str(server.server_address[0]), int(server.server_address[1])
    with open_bus(bus_config, SERVICE) as bus:
        inbox = Inbox()
        for key, tag in ((bus.keys.dialog_all, "dialog"), (bus.keys.anomaly, "anomaly"),
                         (bus.keys.characterisation, "characterisation"), (bus.keys.diagnosis, "diagnosis"),
                         (bus.keys.diagnosis_ack_all, "ack")):
            bus.subscribe(key, inbox, tag=tag)
        bus.watch_health(inbox)
        console = Console(bus, settings, load_taxonomy(), stop)
        with web(server, console):
            log.info("aura console on http://%s:%d/ (key root %s)", host, port, bus.keys.root)
            print(f"aura console: http://{host}:{port}/", flush=True)
            console.fetch_history()
            if ready is not None:
                ready.set()
            run_loop(inbox, console.handle, stop, log, tick=console.tick, tick_interval=0.25)
