"""The service's handling, with a stand-in for the bus: repeats, bad payloads, memory replies, the backlog."""

import itertools
from typing import Any

import pytest

from aura.common.bus import Inbox, Message
from aura.common.keys import Keys
from aura.common.llm import LLMSettings, StructuredChat
from aura.common.schemas import Characterisation, DialogTurn, SearchHit, SearchResult, encode
from aura.lab.fakes.ollama_server import OllamaServer
from aura.lab.fakes.samples import DEG, build
from aura.services.agent_a.config import AgentASettings
from aura.services.agent_a.service import AgentA

HEADING = [("heading", 2 * DEG, 35 * DEG, 0.8), ("yaw_rate", 0.0, 0.01, 0.01)]


class StubBus:
    """What AgentA uses of aura.common.bus.Bus, recording what it is asked and what it publishes."""

    def __init__(self, replies: list[bytes]) -> None:
        self.keys = Keys("aura")
        self.replies = replies
        self.asked: list[tuple[str, float]] = []
        self.published: list[tuple[str, Any]] = []
        self._seq = itertools.count(1)

    def next_seq(self) -> int:
        return next(self._seq)

    def ask(self, key: str, payload: Any, timeout: float = 2.0) -> list[bytes]:
        self.asked.append((key, timeout))
        return self.replies

    def put(self, key: str, payload: Any) -> None:
        self.published.append((key, payload))


def message(tag: str, payload: bytes) -> Message:
    return Message(tag, f"aura/{tag}", payload)


def memory_reply(label: str = "magnetic_interference") -> bytes:
    return encode(SearchResult(hits=[SearchHit(id="case-1", score=0.9, payload={"label": label})]))


def test_each_anomaly_once_with_memorys_cases_and_the_open_session() -> None:
    bus = StubBus([memory_reply()])
    agent = AgentA(bus, AgentASettings(search_timeout_s=0.25), None)  # type: ignore[arg-type]
    agent.handle(message("dialog", encode(DialogTurn(vehicle="rov1", session="s1", turn=0, who="agent",
                                                      kind="hypotheses"))))
    anomaly = encode(build(HEADING, anomaly_id="x1"))
    agent.handle(message("anomaly", anomaly))
    agent.handle(message("anomaly", anomaly))
    assert bus.asked == [("aura/memory/search", 0.25)]
    ((key, c),) = bus.published
    assert key == "aura/characterisation" and isinstance(c, Characterisation)
    assert c.session == "s1" and c.suspected is not None and c.retrieved[0].case_id == "case-1"


def test_memory_silent_and_bad_payloads(caplog: pytest.LogCaptureFixture) -> None:
    bus = StubBus([])
    agent = AgentA(bus, AgentASettings(), None)  # type: ignore[arg-type]
    for _ in range(5):
        agent.handle(message("anomaly", b"\xc1garbage"))
    agent.handle(message("anomaly", encode(build(HEADING, anomaly_id="x2"))))
    ((_, c),) = bus.published
    assert "memory did not answer" in c.text and c.retrieved == []
    bad = [r for r in caplog.records if "ignored a payload" in r.getMessage()]
    assert len(bad) == 1, "a storm of bad payloads is one line, then a summary later"


def test_a_backlog_skips_the_llm() -> None:
    inbox = Inbox()
    for _ in range(5):
        inbox.put(message("anomaly", b"waiting"))
    with OllamaServer() as server:
        chat = StructuredChat(LLMSettings(backend="ollama", timeout_s=2.0), host=server.host)
        bus = StubBus([memory_reply()])
        agent = AgentA(bus, AgentASettings(max_backlog_for_llm=3), chat, inbox)  # type: ignore[arg-type]
        agent.handle(message("anomaly", encode(build(HEADING, anomaly_id="x3"))))
        assert server.calls == []
    ((_, c),) = bus.published
    assert c.backend == "rules (deterministic, fallback: 5 messages waiting)"
