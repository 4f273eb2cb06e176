"""`aura agent-a` as a real process with Zenoh peers on loopback: anomaly in, memory asked, characterisation out."""

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from aura.common.bus import Inbox, open_bus, reply
from aura.common.schemas import (
    Characterisation,
    DialogTurn,
    SearchHit,
    SearchQuery,
    SearchResult,
    decode,
)
from aura.lab.fakes.ollama_server import OllamaServer
from aura.lab.fakes.samples import DEG, build

pytestmark = pytest.mark.integration

HEADING = [("heading", 2 * DEG, 35 * DEG, 0.8), ("yaw_rate", 0.0, 0.01, 0.01)]


@pytest.fixture
def agent_a(aura: Any, tmp_path: Path) -> Callable[..., Any]:
    """agent_a(port, root, *flags): `aura agent-a` listening on the port, logging to tmp_path/agent_a.log."""

    def start(port: int, root: str, *args: str) -> Any:
        return aura(["agent-a", "--listen", f"tcp/127.0.0.1:{port}", "--log-level", "DEBUG", *args],
                    env={"AURA_BUS__ROOT": root}, log=tmp_path / "agent_a.log", clean=False)

    return start


def characterisations(inbox: Inbox, into: list[Characterisation]) -> list[Characterisation]:
    while (m := inbox.get(timeout=0)) is not None:
        if m.tag == "out":
            into.append(decode(m.payload, Characterisation))
    return into


def test_anomaly_to_characterisation_with_memory_and_an_open_session(
    tmp_path: Path, free_port: Any, bus_root: str, peer: Any, agent_a: Any, wait_for: Any, wait_serving: Any,
) -> None:
    port, root, log = free_port(), bus_root, tmp_path / "agent_a.log"
    queries: list[SearchQuery] = []
    with agent_a(port, root) as proc, open_bus(peer(root, port), "memory") as bus:
        inbox = Inbox()
        bus.subscribe(bus.keys.characterisation, inbox, tag="out")
        search = Inbox()
        bus.serve(bus.keys.memory_search, search, tag="search")
        wait_serving(bus, proc, log, "agent_a")
        out: list[Characterisation] = []

        def answer_memory() -> None:
            while (m := search.get(timeout=0)) is not None:
                assert m.query is not None
                queries.append(decode(m.payload, SearchQuery))
                hit = SearchHit(id="case-12", score=0.85, payload={"label": "magnetic_interference", "lesson": "x"})
                reply(m.query, SearchResult(hits=[hit]))

        anomaly = build(HEADING, anomaly_id="a-77")

        def publish() -> None:
            answer_memory()
            if not out:  # repeated until heard: the agent ignores repeats; garbage must not stop it
                bus.session.put(bus.keys.anomaly, b"\x00not msgpack")
                bus.put(bus.keys.anomaly, anomaly)

        wait_for(lambda: bool(characterisations(inbox, out)), "a characterisation", every=publish)
        first = out[0]
        assert first.anomaly.id == "a-77" and queries and queries[0].anomaly is not None
        assert first.suspected is not None and first.suspected.label == "magnetic_interference"
        assert "case-12" in first.text and first.backend == "rules (deterministic)"
        assert first.session is None  # no dialog open yet

        # Agent B opens a session for rov1: later anomalies of rov1 are marked to join it
        turn = DialogTurn(vehicle="rov1", session="rov1-s1", turn=0, who="agent", kind="question")
        n = iter(range(1000))

        def next_anomaly() -> None:
            answer_memory()
            bus.put(bus.keys.dialog_agent("rov1-s1"), turn)
            bus.put(bus.keys.anomaly, build(HEADING, anomaly_id=f"b-{next(n)}"))

        wait_for(lambda: any(c.session == "rov1-s1" for c in characterisations(inbox, out)),
                 "a characterisation that joins the open session", every=next_anomaly)
        time.sleep(0.3)  # let any duplicate arrive before counting
        characterisations(inbox, out)
    ids = [c.anomaly.id for c in out]
    assert len(ids) == len(set(ids)), "one characterisation per anomaly, however often it is heard"
    assert ids.count("a-77") == 1
    assert "ignored a payload" in log.read_text()


def test_llm_slow_and_memory_down_still_give_a_deterministic_answer(
    tmp_path: Path, free_port: Any, bus_root: str, peer: Any, agent_a: Any, wait_for: Any, wait_serving: Any,
) -> None:
    port, root, log = free_port(), bus_root, tmp_path / "agent_a.log"
    with OllamaServer(mode="slow", delay_s=10.0) as server, \
            agent_a(port, root, "--llm", "ollama", "--ollama-host", server.host, "--timeout", "0.5") as proc, \
            open_bus(peer(root, port), "detector") as bus:
        inbox = Inbox()
        bus.subscribe(bus.keys.characterisation, inbox, tag="out")
        wait_serving(bus, proc, log, "agent_a")
        out: list[Characterisation] = []
        anomaly = build(HEADING, anomaly_id="a-78")
        wait_for(lambda: bool(characterisations(inbox, out)), "a characterisation",
                 every=lambda: bus.put(bus.keys.anomaly, anomaly) if not out else None)
        assert server.calls and server.calls[0].model == "gemma3:4b"
    c = out[0]
    assert c.backend == "rules (deterministic, fallback: timeout after 0.5 s)"
    # no case to cite, but the heading's pattern is clearly magnetic interference's in the taxonomy
    assert c.suspected is not None and c.suspected.label == "magnetic_interference"
    assert "no validated case yet" in c.text and "memory did not answer" in c.text
    assert c.text.startswith("Observed vehicle heading is 35 degrees, while expected heading is 2 degrees.")
