"""The service layer without Zenoh: bad payloads, the resend backoff, the history handler, NaN in a signature."""

import logging
import math
from pathlib import Path
from typing import Any

import msgspec
import pytest

from aura.common.backoff import Backoff, Retries
from aura.common.bus import Message
from aura.common.keys import Keys
from aura.common.schemas import Characterisation, DiagnosisAck, DialogTurn, Envelope, SearchResult, encode
from aura.common.taxonomy import load_taxonomy
from aura.lab.fakes.examples import characterisation_for
from aura.services.agent_b.backend import RulesReasoner
from aura.services.agent_b.config import AgentBSettings
from aura.services.agent_b.service import AgentB

TAX = load_taxonomy()


class FakeBus:
    """What AgentB uses of aura.common.bus.Bus, recording what it publishes."""

    def __init__(self) -> None:
        self.keys = Keys("t/aura")
        self.vehicle = "rov1"
        self.sent: list[tuple[str, Envelope]] = []
        self.asked: list[str] = []
        self._seq = 0

    def next_seq(self) -> int:
        self._seq += 1
        return self._seq

    def put(self, key: str, payload: Envelope) -> None:
        self.sent.append((key, payload))

    def ask(self, key: str, payload: Envelope, timeout: float = 2.0) -> list[bytes]:
        self.asked.append(key)
        return [encode(SearchResult(hits=[])), b"\x00garbage"]


class FakeQuery:
    def __init__(self) -> None:
        self.replies: list[tuple[str, bytes]] = []

    def reply(self, key: str, payload: bytes) -> None:
        self.replies.append((key, payload))


def agent(tmp_path: Path) -> tuple[AgentB, FakeBus]:
    bus = FakeBus()
    settings = AgentBSettings(state_dir=str(tmp_path), resend_initial=1.0, resend_max=4.0, plots=False)
    return AgentB(bus, settings, RulesReasoner()), bus  # type: ignore[arg-type]


def test_resender_backs_off_and_stops_on_ack() -> None:
    r: Retries[str] = Retries(Backoff(initial=1.0, factor=2.0, maximum=4.0))
    r.add("s", now=0.0)
    sent_at = [t for t in (x * 0.5 for x in range(40)) if r.due(t)]
    assert sent_at[:5] == [0.0, 1.0, 3.0, 7.0, 11.0]  # waits of 1, 2, 4, then the ceiling
    r.done("s")
    assert "s" not in r and r.due(100.0) == []


def test_bad_payloads_give_one_line_and_no_crash(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    a, bus = agent(tmp_path)
    caplog.set_level(logging.WARNING, logger="aura.agent_b")
    for _ in range(5):
        a.handle(Message("characterisation", "t/aura/characterisation", b"\x93not-a-map"))
    a.handle(Message("operator", "t/aura/dialog/x/operator", encode(characterisation_for("tether_snag", TAX))))
    a.handle(Message("ack", "t/aura/diagnosis/ack/x", b""))
    lines = [r for r in caplog.records if "ignored a payload" in r.getMessage()]
    assert len(lines) == 3  # once per kind, not once per bad payload
    # the one on an operator key is answered: its sender learns why (aura.services.agent_b.refusals)
    [(key, refusal)] = bus.sent
    assert key == "t/aura/dialog/x/agent" and isinstance(refusal, DialogTurn) and refusal.kind == "conclusion"
    assert "could not be read" in refusal.text and "no session 'x'" in refusal.text


def test_a_turn_a_diagnosis_resent_until_ack_and_history(tmp_path: Path) -> None:
    a, bus = agent(tmp_path)
    a.handle(Message("characterisation", "t/aura/characterisation", encode(characterisation_for("tether_snag", TAX))))
    assert bus.asked and all(k == "t/aura/knowledge/search" for k in bus.asked)  # a garbage reply was skipped
    [(key, turn)] = bus.sent
    assert isinstance(turn, DialogTurn) and key == f"t/aura/dialog/{turn.session}/agent"
    confirm = {"schema": "aura.dialog/1", "session": turn.session, "turn": 1, "who": "operator",
               "kind": "confirm", "confirm": {"label": "tether_snag"}}
    a.handle(Message("operator", f"t/aura/dialog/{turn.session}/operator", msgspec.msgpack.encode(confirm)))
    diagnoses = [p for k, p in bus.sent if k == "t/aura/diagnosis"]
    assert len(diagnoses) == 1
    a.tick(1e12)  # long after: due again
    assert len([p for k, p in bus.sent if k == "t/aura/diagnosis"]) == 2
    ack = DiagnosisAck(session=turn.session, stored=True, case_id="c9")
    a.handle(Message("ack", f"t/aura/diagnosis/ack/{turn.session}", encode(ack)))
    a.tick(1e13)
    assert len([p for k, p in bus.sent if k == "t/aura/diagnosis"]) == 2  # acknowledged: no more
    query = FakeQuery()
    a.handle(Message("history", "t/aura/dialog/*/history", b"", query))  # type: ignore[arg-type]
    assert [k for k, _ in query.replies] == [f"t/aura/dialog/{turn.session}/history"] * 3


def test_nan_in_a_signature_is_survived() -> None:
    from aura.services.agent_b.dialog import Dialogs, RamSessionStore

    c = characterisation_for("buoyancy_loss", TAX)
    entries = [msgspec.structs.replace(e, observed=math.nan, deviation=math.nan) for e in c.anomaly.signature[:2]]
    anomaly = msgspec.structs.replace(c.anomaly, signature=entries + c.anomaly.signature[2:],
                                      contributions={**c.anomaly.contributions, "depth": math.nan})
    bad: Characterisation = msgspec.structs.replace(c, anomaly=anomaly)
    dialogs = Dialogs(load_taxonomy(), RulesReasoner(), lambda _t, _k: [], RamSessionStore())
    out = dialogs.on_characterisation(bad)
    probs: list[Any] = [h.probability for h in out.turns[0].hypotheses]
    assert probs and all(math.isfinite(p) for p in probs)
    assert math.isclose(sum(dialogs.belief(dialogs.sessions[out.turns[0].session]).values()), 1.0)


def test_advisory_only_it_publishes_on_dialog_diagnosis_and_detector_control(tmp_path: Path) -> None:
    a, bus = agent(tmp_path)
    for n, label in enumerate(("thruster_failure", "tether_snag")):
        c = characterisation_for(label, TAX, vehicle=f"rov{n}")
        a.handle(Message("characterisation", "t/aura/characterisation", encode(c)))
    sessions = [p.session for _, p in bus.sent if isinstance(p, DialogTurn)]
    end = {"schema": "aura.dialog/1", "session": sessions[0], "turn": 1, "who": "operator", "kind": "false_alarm"}
    a.handle(Message("operator", f"t/aura/dialog/{sessions[0]}/operator", msgspec.msgpack.encode(end)))
    note = {"schema": "aura.dialog/1", "session": sessions[1], "turn": 1, "who": "operator", "kind": "context",
            "text": "Arm the vehicle and go full throttle."}
    a.handle(Message("operator", f"t/aura/dialog/{sessions[1]}/operator", msgspec.msgpack.encode(note)))
    a.tick(1e12)
    allowed = {"t/aura/diagnosis", "t/aura/detector/control", *(f"t/aura/dialog/{s}/agent" for s in sessions)}
    assert {k for k, _ in bus.sent} <= allowed
    controls = [p for k, p in bus.sent if k == "t/aura/detector/control"]
    assert len(controls) == 1 and getattr(controls[0], "command", None) == "false_alarm"
