"""`aura agent-b` as a real process with a Zenoh peer on loopback: a characterisation in, a dialog, a diagnosis
resent until memory acknowledges it, and a restart mid-session that loses nothing."""

import json
from pathlib import Path
from typing import Any

import pytest
import zenoh

from aura.common.bus import Inbox, Message, open_bus, reply
from aura.common.config import BusConfig
from aura.common.schemas import (
    CheckAnswer,
    Confirmation,
    Diagnosis,
    DiagnosisAck,
    DialogTurn,
    SearchHit,
    SearchQuery,
    SearchResult,
    decode,
)
from aura.common.taxonomy import load_taxonomy
from aura.lab.fakes.examples import characterisation_for
from aura.lab.fakes.ollama_server import ChatCall, OllamaServer
from aura.services.agent_b.store import FileStore

pytestmark = pytest.mark.integration

class Harness:
    """`aura agent-b` on one port and key root, restartable on the same state directory."""

    def __init__(self, tmp: Path, port: int, root: str, aura: Any) -> None:
        self.port = port
        self.root = root
        self.state = tmp / "state"
        self.log = tmp / "agent_b.log"
        self._aura = aura

    def agent_b(self, plots: bool = False, *extra: str) -> Any:
        env = {"AURA_BUS__ROOT": self.root, "AURA_AGENT_B__RESEND_INITIAL": "0.2",
               "AURA_AGENT_B__PLOTS": "true" if plots else "false"}
        return self._aura(["agent-b", "--listen", f"tcp/127.0.0.1:{self.port}", "--state-dir", str(self.state),
                           "--log-level", "DEBUG", *extra], env=env, log=self.log, clean=False)

    def peer(self) -> BusConfig:
        return BusConfig(connect=[f"tcp/127.0.0.1:{self.port}"], root=self.root)


@pytest.fixture
def h(tmp_path: Path, free_port: Any, bus_root: str, aura: Any) -> Harness:
    return Harness(tmp_path, free_port(), bus_root, aura)


def received(inbox: Inbox, into: list[Message]) -> list[Message]:
    while (m := inbox.get(timeout=0)) is not None:
        into.append(m)
    return into


def agent_turns(messages: list[Message]) -> list[DialogTurn]:
    return [decode(m.payload, DialogTurn) for m in messages if m.tag == "dialog" and m.key.endswith("/agent")]


def operator(session: str, turn: int, kind: str, **kw: object) -> DialogTurn:
    return DialogTurn(session=session, turn=turn, who="operator", kind=kind, seq=turn, **kw)  # type: ignore[arg-type]


def test_characterisation_to_acknowledged_diagnosis(h: Harness, wait_for: Any, wait_serving: Any) -> None:
    c = characterisation_for("tether_snag", load_taxonomy(), seed=7)
    with h.agent_b(plots=True) as proc, open_bus(h.peer(), "memory") as bus:
        inbox = Inbox()
        bus.subscribe(bus.keys.dialog_all, inbox, tag="dialog")
        bus.subscribe(bus.keys.diagnosis, inbox, tag="diagnosis")
        bus.serve(bus.keys.knowledge_search, inbox, tag="search")
        wait_serving(bus, proc, h.log, "agent_b")
        seen: list[Message] = []

        def serve_search() -> None:
            for m in received(inbox, seen):
                if m.tag == "search" and m.query is not None:
                    q = decode(m.payload, SearchQuery)
                    hit = SearchHit(id="doc-fathom", score=0.9, payload={"source": "docs.bluerobotics.com/fathom-r2/",
                                                                         "text": f"About: {q.text[:40]}"})
                    reply(m.query, SearchResult(hits=[hit]))

        def publish() -> None:
            serve_search()
            bus.put(bus.keys.characterisation, c)  # again until it is heard: a duplicate is ignored

        wait_for(lambda: bool(agent_turns(seen)), "the agent's first turn", every=publish)
        first = agent_turns(seen)[0]
        assert first.kind == "question" and first.check
        [picture] = first.attachments  # the residual picture, written beside the sessions
        assert Path(picture).is_file() and Path(picture).read_bytes().startswith(b"\x89PNG")
        snag = next(x for x in first.hypotheses if x.label == "tether_snag")
        assert "docs.bluerobotics.com/fathom-r2/" in snag.sources  # grounded by the knowledge search

        answer = load_taxonomy().check(first.check).expected_answer("tether_snag")
        bus.put(bus.keys.dialog_operator(first.session),
                operator(first.session, 1, "answer", answer=CheckAnswer(check=first.check, value=answer)))
        wait_for(lambda: len(agent_turns(seen)) >= 2, "the agent's answer", every=serve_search)
        bus.put(bus.keys.dialog_operator(first.session),
                operator(first.session, 3, "confirm", confirm=Confirmation(label="tether_snag")))

        def diagnoses() -> list[Diagnosis]:
            return [decode(m.payload, Diagnosis) for m in received(inbox, seen) if m.tag == "diagnosis"]

        wait_for(lambda: len(diagnoses()) >= 2, "the diagnosis, sent again while memory is silent")
        d = diagnoses()[0]
        assert d.root_cause is not None and d.root_cause.label == "tether_snag" and d.turns == 2
        assert any(t.kind == "conclusion" for t in agent_turns(seen))
        bus.put(bus.keys.diagnosis_ack(d.session), DiagnosisAck(session=d.session, stored=True, case_id="c-1"))

        def acked() -> bool:
            sessions = FileStore(h.state).load_all()
            return bool(sessions) and sessions[0].acked and sessions[0].case_id == "c-1"

        wait_for(acked, "the acknowledgement on disk")


def test_restart_mid_session_loses_nothing(h: Harness, wait_for: Any, wait_serving: Any) -> None:
    c = characterisation_for("magnetic_interference", load_taxonomy(), seed=2, primed=True)
    with open_bus(h.peer(), "operator") as bus:
        inbox = Inbox()
        bus.subscribe(bus.keys.dialog_all, inbox, tag="dialog")
        bus.subscribe(bus.keys.diagnosis, inbox, tag="diagnosis")
        seen: list[Message] = []
        with h.agent_b() as proc:
            wait_serving(bus, proc, h.log, "agent_b")
            wait_for(lambda: bool(agent_turns(received(inbox, seen))), "the first turn",
                     every=lambda: bus.put(bus.keys.characterisation, c))
            first = agent_turns(seen)[0]
            bus.put(bus.keys.dialog_operator(first.session),
                    operator(first.session, 1, "context", text="We are working beside a steel pile."))
            wait_for(lambda: len(agent_turns(received(inbox, seen))) >= 2, "the reply to the context")
        # agent-b is stopped mid-session; a new process picks the session up from its state directory.
        with h.agent_b() as proc:
            wait_serving(bus, proc, h.log, "agent_b")
            history: list[DialogTurn] = []

            def ask_history() -> None:
                replies = bus.session.get(bus.keys.dialog_history(first.session), timeout=2.0,
                                          consolidation=zenoh.ConsolidationMode.NONE)
                history[:] = [decode(r.ok.payload.to_bytes(), DialogTurn) for r in replies if r.ok is not None]

            wait_for(lambda: len(history) >= 3, "the session's history after the restart", every=ask_history)
            assert [t.kind for t in history[:3]] == ["question", "context", "question"]
            assert history[1].text == "We are working beside a steel pile."
            bus.put(bus.keys.dialog_operator(first.session),
                    operator(first.session, 3, "confirm", confirm=Confirmation(label="magnetic_interference")))
            wait_for(lambda: any(m.tag == "diagnosis" for m in received(inbox, seen)), "the diagnosis")
            d = next(decode(m.payload, Diagnosis) for m in seen if m.tag == "diagnosis")
            assert d.turns == 2  # the context before the restart and the confirm after it
            assert [t.kind for t in d.transcript][:3] == ["question", "context", "question"]


def test_the_ollama_backend_and_its_fallback_in_the_process(h: Harness, wait_for: Any, wait_serving: Any) -> None:
    def answer(call: ChatCall) -> str:
        props = call.format.get("properties", {}) if isinstance(call.format, dict) else {}
        if "queries" in props:
            return json.dumps({"queries": ["BlueROV2 compass interference near steel"]})
        if "hypotheses" in props:
            return json.dumps({"hypotheses": [{"label": "magnetic_interference", "probability": 0.9,
                                               "evidence": ["heading jumped with no yaw rate"]}]})
        return json.dumps({"factors": [], "note": "nothing new"})

    c = characterisation_for("magnetic_interference", load_taxonomy(), seed=9)
    with OllamaServer(answer) as server, open_bus(h.peer(), "operator") as bus:
        inbox = Inbox()
        bus.subscribe(bus.keys.dialog_all, inbox, tag="dialog")
        seen: list[Message] = []
        with h.agent_b(False, "--llm", "ollama", "--ollama-host", server.host) as proc:
            wait_serving(bus, proc, h.log, "agent_b")
            wait_for(lambda: bool(agent_turns(received(inbox, seen))), "the first turn",
                     every=lambda: bus.put(bus.keys.characterisation, c))
            first = agent_turns(seen)[0]
            assert first.backend == "ollama (gemma3:27b)"
            assert server.calls and all(call.model == "gemma3:27b" for call in server.calls)
            server.mode = "refused"  # Ollama goes away mid-session
            bus.put(bus.keys.dialog_operator(first.session),
                    operator(first.session, 1, "context", text="Visibility is poor."))
            wait_for(lambda: len(agent_turns(received(inbox, seen))) >= 2, "the reply on the rules backend")
            second = agent_turns(seen)[1]
            assert second.backend is not None and second.backend.startswith("rules (deterministic, fallback:")
