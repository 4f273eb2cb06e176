"""The Zenoh adapter every service uses: a session, its liveliness token, and samples as an inbox.

Zenoh runs callbacks on its own threads, so the callbacks here only put the raw bytes into the
service's :class:`Inbox`; the service's own loop decodes and does the work.
"""

import contextlib
import itertools
import json
import logging
import queue
import socket
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import zenoh

from aura.common import delivery
from aura.common.config import BusConfig, ConfigError
from aura.common.keys import Keys
from aura.common.logs import Throttled
from aura.common.schemas import Envelope, encode

log = logging.getLogger("aura.bus")


def free_port(kind: int = socket.SOCK_STREAM) -> int:
    """A loopback port nobody listens on now (TCP by default, socket.SOCK_DGRAM for UDP)."""
    with socket.socket(socket.AF_INET, kind) as probe:
        probe.bind(("127.0.0.1", 0))
        port: int = probe.getsockname()[1]
        return port


RECONNECT = {"period_init_ms": 250, "period_max_ms": 1000, "period_increase_factor": 2}


def zenoh_config(bus: BusConfig) -> zenoh.Config:
    """Zenoh's config: the user's JSON5 file if any, then the explicit mode and endpoints on top.

    A file or setting Zenoh cannot use is a ConfigError that names it.
    """
    try:
        conf = zenoh.Config.from_file(bus.zenoh) if bus.zenoh else zenoh.Config()
    except zenoh.ZError as exc:
        raise ConfigError(f"Zenoh configuration file {bus.zenoh}: {exc}") from None

    def insert(key: str, value: object, setting: str) -> None:
        try:
            conf.insert_json5(key, json.dumps(value))
        except zenoh.ZError as exc:
            raise ConfigError(f"[bus] {setting} = {value!r} is not a valid Zenoh {key}: {exc}") from None

    if bus.mode:
        insert("mode", bus.mode, "mode")
    if bus.connect:
        insert("connect/endpoints", bus.connect, "connect")
    if bus.listen:
        insert("listen/endpoints", bus.listen, "listen")
    if not bus.zenoh or bus.scouting:
        # A file decides scouting for itself; otherwise peers meet only through explicit endpoints.
        insert("scouting/multicast/enabled", bus.scouting, "scouting")
    if bus.connect and not bus.zenoh:
        # Back to a restarted router within a second of its return: Zenoh's default retries at 1, 2, then every 4 s
        # (a session reconnected 1.1-3.1 s after a router restart, 0.8-1.8 s with this; measured on loopback).
        insert("connect/retry", RECONNECT, "connect")
    return conf


@dataclass(frozen=True)
class Message:
    """One thing that arrived: a sample (``query`` is None) or a query to answer."""

    tag: str
    key: str
    payload: bytes
    query: zenoh.Query | None = None


class Inbox:
    """A bounded channel from Zenoh's threads to the service loop; the oldest sample goes when full, counted
    and logged (at most one line per interval)."""

    def __init__(self, capacity: int = 4096) -> None:
        self._queue: queue.Queue[Message] = queue.Queue(maxsize=capacity)
        self.dropped = 0
        self._warn = Throttled(log)

    def put(self, message: Message) -> None:
        while True:
            try:
                self._queue.put_nowait(message)
                return
            except queue.Full:
                with contextlib.suppress(queue.Empty):
                    lost = self._queue.get_nowait()
                    self.dropped += 1
                    self._warn.warning("inbox-full", "the service fell behind: dropped the oldest waiting sample "
                                       "(on %s; %d dropped so far)", lost.key, self.dropped)

    def get(self, timeout: float | None) -> Message | None:
        try:
            return self._queue.get(timeout=timeout)
        except queue.Empty:
            return None

    def __len__(self) -> int:
        return self._queue.qsize()

    def drain(self) -> list[Message]:
        """Everything waiting now, in order of arrival (what a stopping service still has to finish)."""
        out: list[Message] = []
        with contextlib.suppress(queue.Empty):
            while True:
                out.append(self._queue.get_nowait())
        return out


def _payload_bytes(payload: zenoh.ZBytes | None) -> bytes:
    return b"" if payload is None else payload.to_bytes()


@dataclass
class Bus:
    """An open session for one service: publish payloads, subscribe and serve into an inbox, ask."""

    session: zenoh.Session
    keys: Keys
    service: str
    vehicle: str
    _stack: contextlib.ExitStack = field(default_factory=contextlib.ExitStack)
    _publishers: dict[str, Any] = field(default_factory=dict)
    _seq: Iterator[int] = field(default_factory=lambda: itertools.count(1))
    history: int = 32
    heartbeat_s: float = 1.0
    misses: delivery.Misses = field(default_factory=delivery.Misses)  # events seen missed and not recovered

    def next_seq(self) -> int:
        return next(self._seq)

    def put(self, key: str, payload: Envelope) -> None:
        publisher = self._publishers.get(key)
        if publisher is None:
            if delivery.is_event(self.keys, key):
                declared = delivery.event_publisher(self.session, key, self.history, self.heartbeat_s)
            else:
                declared = self.session.declare_publisher(key)
            publisher = self._stack.enter_context(declared)
            self._publishers[key] = publisher
        publisher.put(delivery.wire(encode(payload)))

    def subscribe(self, key: str, inbox: Inbox, tag: str | None = None) -> None:
        """Samples on ``key`` into ``inbox``; on an event key, also what its publishers still hold from before
        this subscriber started or from a gap (so a service that was down catches up)."""
        label = tag or key

        def on_sample(sample: zenoh.Sample) -> None:
            inbox.put(Message(label, str(sample.key_expr), _payload_bytes(sample.payload)))

        if delivery.is_event(self.keys, key):
            subscriber, listener = delivery.event_subscriber(self.session, key, on_sample, self.misses)
            self._stack.enter_context(subscriber)
            self._stack.enter_context(listener)
        else:
            self._stack.enter_context(self.session.declare_subscriber(key, on_sample))

    def serve(self, key: str, inbox: Inbox, tag: str | None = None) -> None:
        """Declare a queryable; each query arrives in ``inbox`` and is answered with :func:`reply`."""
        label = tag or key

        def on_query(query: zenoh.Query) -> None:
            inbox.put(Message(label, str(query.key_expr), _payload_bytes(query.payload), query))

        self._stack.enter_context(self.session.declare_queryable(key, on_query))

    def ask(self, key: str, payload: Envelope, timeout: float = 2.0) -> list[bytes]:
        """Send a query and collect the payloads of the replies that came within ``timeout`` seconds."""
        answers: list[bytes] = []
        for reply in self.session.get(key, payload=delivery.wire(encode(payload)), timeout=timeout):
            if reply.ok is not None:
                answers.append(_payload_bytes(reply.ok.payload))
            else:
                err = reply.err
                detail = _payload_bytes(err.payload if err else None)
                log.warning("query %s got an error reply: %s", key, detail)
        return answers

    def watch_health(self, inbox: Inbox, tag: str = "health") -> None:
        """Liveliness of every service: a sample per token appearing (PUT) or vanishing (DELETE)."""

        def on_token(sample: zenoh.Sample) -> None:
            kind = "up" if sample.kind == zenoh.SampleKind.PUT else "down"
            inbox.put(Message(tag, str(sample.key_expr), kind.encode()))

        self._stack.enter_context(
            self.session.liveliness().declare_subscriber(self.keys.health_all, on_token, history=True)
        )

    def alive(self, timeout: float = 1.0) -> set[str]:
        """The services whose liveliness token is present now."""
        prefix = self.keys.health("telemetry").rsplit("/", 1)[0] + "/"
        found = set()
        for reply in self.session.liveliness().get(self.keys.health_all, timeout=timeout):
            if reply.ok is not None:
                found.add(str(reply.ok.key_expr).removeprefix(prefix))
        return found

    def close(self) -> None:
        self._stack.close()


def reply(query: zenoh.Query, payload: Envelope) -> None:
    query.reply(query.key_expr, delivery.wire(encode(payload)))


# A session told where to connect that has met no one after this long says so: Zenoh goes on trying in silence.
ALONE_AFTER_S = 3.0


def connected(session: zenoh.Session, timeout: float) -> bool:
    """Whether the session meets a peer or a router within ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while not (list(session.info.peers_zid()) or list(session.info.routers_zid())):
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.05)
    return True


def _say_if_alone(session: zenoh.Session, config: BusConfig, service: str, done: threading.Event) -> None:
    if not done.wait(ALONE_AFTER_S) and not connected(session, 0.0) and not done.is_set():
        log.warning("%s: nothing answers at %s after %.0f s; Zenoh keeps trying", service, ", ".join(config.connect),
                    ALONE_AFTER_S)


@contextlib.contextmanager
def open_bus(config: BusConfig, service: str, *, say_alone: bool = True, **_: Any) -> Iterator[Bus]:
    """A Zenoh session for ``service`` with its liveliness token ``<root>/health/<service>``.

    ``say_alone``: log a warning when no one answers at ``connect`` within ALONE_AFTER_S (not for a command whose
    own hub is still starting).
    """
    keys = Keys(config.root)
    done = threading.Event()
    with zenoh.open(zenoh_config(config)) as session:
        bus = Bus(session, keys, service, config.vehicle, history=config.history, heartbeat_s=config.heartbeat_s)
        if config.connect and say_alone:
            threading.Thread(target=_say_if_alone, args=(session, config, service, done), name="bus-alone",
                             daemon=True).start()
        try:
            with session.liveliness().declare_token(keys.health(service)):
                yield bus
        finally:
            done.set()
            bus.close()
