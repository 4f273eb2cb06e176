"""aura.common.bus and aura.common.service on real Zenoh peers over loopback (scouting off, free ports)."""

import contextlib
import logging
import threading
from collections.abc import Callable, Iterator
from typing import Any

import pytest
import zenoh

from aura.common.bus import Bus, Inbox, Message, open_bus, reply
from aura.common.config import BusConfig
from aura.common.schemas import (
    Anomaly,
    PayloadError,
    SearchHit,
    SearchQuery,
    SearchResult,
    Telemetry,
    decode,
    encode,
)
from aura.common.service import run_loop

pytestmark = pytest.mark.integration

DEADLINE = 30.0  # generous: the machine is shared; nothing is asserted about how fast it was


def tokens(bus: Bus, key: str) -> set[str]:
    return {str(r.ok.key_expr) for r in bus.session.liveliness().get(key, timeout=1.0) if r.ok is not None}


@contextlib.contextmanager
def ready_marker(bus: Bus, name: str) -> Iterator[str]:
    """A liveliness token declared after the declarations it stands for (they travel in order)."""
    key = f"{bus.keys.root}/test/ready/{name}"
    with bus.session.liveliness().declare_token(key):
        yield key


class Peers:
    def __init__(self, port: int, root: str) -> None:
        self.port = port
        self.root = root
        self.listen = f"tcp/127.0.0.1:{self.port}"

    def listener(self) -> BusConfig:
        return BusConfig(listen=[self.listen], root=self.root, vehicle="rov9")

    def connector(self) -> BusConfig:
        return BusConfig(connect=[self.listen], root=self.root, vehicle="rov9")


@pytest.fixture
def peers(free_port: Any, bus_root: str) -> Peers:
    return Peers(free_port(), bus_root)


@pytest.fixture
def pair(peers: Peers, wait_for: Any) -> Iterator[tuple[Bus, Bus]]:
    """``memory`` listening, ``operator`` connected to it; each sees the other's liveliness token."""
    with open_bus(peers.listener(), "memory") as a, open_bus(peers.connector(), "operator") as b:
        wait_for(lambda: "memory" in b.alive(), "the memory token at the operator")
        wait_for(lambda: "operator" in a.alive(), "the operator token at memory")
        yield a, b


@contextlib.contextmanager
def loop_thread(inbox: Inbox, handle: Callable[[Message], None], log: logging.Logger) -> Iterator[threading.Event]:
    stop = threading.Event()
    thread = threading.Thread(target=run_loop, args=(inbox, handle, stop, log), daemon=True)
    thread.start()
    try:
        yield stop
    finally:
        stop.set()
        thread.join(DEADLINE)
        assert not thread.is_alive()


def test_open_bus_declares_the_services_token(pair: tuple[Bus, Bus]) -> None:
    a, b = pair
    assert {"memory", "operator"} <= b.alive()
    assert tokens(b, a.keys.health("memory")) == {a.keys.health("memory")}
    assert (a.service, a.vehicle, a.keys.root) == ("memory", "rov9", b.keys.root)


def test_put_and_subscribe_through_an_inbox(pair: tuple[Bus, Bus], wait_for: Any) -> None:
    a, b = pair
    inbox = Inbox()
    a.subscribe(a.keys.telemetry_real, inbox, tag="real")
    with ready_marker(a, "sub") as marker:
        wait_for(lambda: marker in tokens(b, marker), "the subscriber")
        sent = [Telemetry(vehicle=b.vehicle, t=1.0 + i, seq=b.next_seq()) for i in range(3)]
        for payload in sent:
            b.put(b.keys.telemetry_real, payload)
        got = [inbox.get(timeout=DEADLINE) for _ in sent]
    assert all(m is not None for m in got)
    messages = [m for m in got if m is not None]
    assert [(m.tag, m.key, m.query) for m in messages] == [("real", a.keys.telemetry_real, None)] * 3
    assert [decode(m.payload, Telemetry) for m in messages] == sent
    assert [p.seq for p in sent] == [1, 2, 3]
    assert inbox.dropped == 0


def test_a_full_inbox_drops_the_oldest(pair: tuple[Bus, Bus], wait_for: Any) -> None:
    a, b = pair
    inbox = Inbox(capacity=3)
    a.subscribe(a.keys.anomaly, inbox)
    with ready_marker(a, "sub") as marker:
        wait_for(lambda: marker in tokens(b, marker), "the subscriber")
        for seq in range(1, 11):
            b.put(b.keys.anomaly, Telemetry(t=float(seq), seq=seq))  # any payload will do
        wait_for(lambda: inbox.dropped == 7 and len(inbox) == 3, "ten samples into an inbox of three")
    kept = [inbox.get(timeout=0) for _ in range(3)]
    assert [decode(m.payload, Telemetry).seq for m in kept if m is not None] == [8, 9, 10]
    assert inbox.get(timeout=0) is None


def test_serve_and_ask(pair: tuple[Bus, Bus], wait_for: Any) -> None:
    a, b = pair
    inbox = Inbox()
    a.serve(a.keys.memory_search, inbox)

    def answer(message: Message) -> None:
        assert message.query is not None
        query = decode(message.payload, SearchQuery)
        hits = [SearchHit(id=f"{query.text}-{i}", score=1.0 - i / 10) for i in range(query.k)]
        reply(message.query, SearchResult(vehicle=a.vehicle, t=query.t, seq=a.next_seq(), hits=hits))

    with loop_thread(inbox, answer, logging.getLogger("test.bus.serve")), ready_marker(a, "queryable") as marker:
        wait_for(lambda: marker in tokens(b, marker), "the queryable")
        answers = b.ask(b.keys.memory_search, SearchQuery(t=5.0, text="weak thruster", k=2), timeout=DEADLINE)
    assert len(answers) == 1
    result = decode(answers[0], SearchResult)
    assert [h.id for h in result.hits] == ["weak thruster-0", "weak thruster-1"]
    assert result.t == 5.0


def test_ask_with_nobody_serving_returns_nothing(pair: tuple[Bus, Bus]) -> None:
    _, b = pair
    assert b.ask(b.keys.knowledge_search, SearchQuery(text="x"), timeout=1.0) == []


def test_liveliness_up_and_down_through_watch_health(peers: Peers, pair: tuple[Bus, Bus], wait_for: Any) -> None:
    a, _ = pair
    inbox = Inbox()
    a.watch_health(inbox)
    seen: list[tuple[str, str]] = []

    def saw(key: str, kind: str) -> Callable[[], bool]:
        def check() -> bool:
            message = inbox.get(timeout=0.1)
            if message is not None:
                assert message.tag == "health"
                seen.append((message.key, message.payload.decode()))
            return (key, kind) in seen
        return check

    wait_for(saw(a.keys.health("operator"), "up"), "the operator's token (history)")
    with open_bus(peers.connector(), "detector") as c:
        wait_for(saw(a.keys.health("detector"), "up"), "the detector coming up")
        assert "detector" in a.alive()
        assert c.service == "detector"
    wait_for(saw(a.keys.health("detector"), "down"), "the detector going down")
    assert "detector" not in a.alive()
    assert {"memory", "operator"} <= a.alive()


def test_a_corrupt_payload_is_reported_and_the_loop_goes_on(
    pair: tuple[Bus, Bus], caplog: pytest.LogCaptureFixture, wait_for: Any
) -> None:
    a, b = pair
    inbox = Inbox()
    a.subscribe(a.keys.telemetry_real, inbox)
    handled: list[Telemetry] = []
    done = threading.Event()

    def handle(message: Message) -> None:
        payload = decode(message.payload, Telemetry)
        handled.append(payload)
        if payload.seq == 2:
            done.set()

    log = logging.getLogger("test.bus.loop")
    with caplog.at_level(logging.WARNING, logger="test.bus.loop"), loop_thread(inbox, handle, log), \
            ready_marker(a, "sub") as marker:
        wait_for(lambda: marker in tokens(b, marker), "the subscriber")
        b.put(b.keys.telemetry_real, Telemetry(t=1.0, seq=1))
        b.session.put(b.keys.telemetry_real, b"\xc1 this is not msgpack")
        b.put(b.keys.telemetry_real, Anomaly(id="x", onset_t=1, detected_t=1, md2=1, threshold=1, dof=1,
                                              p_value=0.5))
        b.session.put(b.keys.telemetry_real, encode(Telemetry(t=1.5)).replace(b"telemetry/1", b"telemetry/9"))
        b.put(b.keys.telemetry_real, Telemetry(t=2.0, seq=2))
        assert done.wait(DEADLINE)
    assert [p.seq for p in handled] == [1, 2]
    warnings = [r.getMessage() for r in caplog.records if r.name == "test.bus.loop"]
    # One line for the key (the others within the rate limit are counted, not logged), then the tally at exit.
    ignored = [w for w in warnings if w.startswith(f"ignored a payload on {a.keys.telemetry_real}")]
    assert len(ignored) == 1 and "not an AURA payload" in ignored[0]
    tally = [w for w in warnings if w.startswith("dropped or failed")]
    assert len(tally) == 1 and tally[0].endswith(f"payload:{a.keys.telemetry_real} 3")


def test_payload_error_is_what_decode_raises_for_bus_bytes() -> None:
    """The loop relies on decode raising PayloadError (and nothing else) for bad bytes."""
    for data in (b"", b"\x00", b"\xff" * 9, zenoh.ZBytes(b"\x93\x01\x02\x03").to_bytes()):
        with pytest.raises(PayloadError):
            decode(data, Telemetry)
