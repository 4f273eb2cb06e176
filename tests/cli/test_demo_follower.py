"""The demo's pilot: an anomaly raised before the injected fault began is a false alarm, and the dive waits on."""

import io
from dataclasses import dataclass, field
from typing import Any

from aura.common.keys import Keys
from aura.common.schemas import (
    Anomaly,
    Characterisation,
    Diagnosis,
    DialogTurn,
    Hypothesis,
    RootCause,
    encode,
)
from aura.demo import Console, Dive, DiveResult, Follower
from aura.lab.fakes.samples import build
from aura.services.agent_b.dialog import session_id


@dataclass
class RecordingBus:
    keys: Keys = field(default_factory=Keys)
    sent: list[tuple[str, Any]] = field(default_factory=list)

    def put(self, key: str, payload: Any) -> None:
        self.sent.append((key, payload))


def _anomaly(anomaly_id: str, onset: float) -> Anomaly:
    return build([("vn", 0.7, 0.4, 1.0)], anomaly_id=anomaly_id, t=onset + 2.0)


def _agent_turn(anomaly: Anomaly, label: str = "tether_snag") -> DialogTurn:
    return DialogTurn(t=anomaly.t, session=session_id("rov1", anomaly.id), turn=0, who="agent", kind="question",
                      text="ranked causes", hypotheses=[Hypothesis(label=label, probability=0.95)],
                      check="tether_tension")


def test_an_anomaly_before_the_fault_is_called_a_false_alarm_and_the_dive_waits_for_the_fault() -> None:
    bus = RecordingBus()
    result = DiveResult(Dive("a dive", "tether_snag:force=40,azimuth=160", fault_at=25.0))
    follower = Follower(result, Console(io.StringIO()), bus, interactive=False)  # type: ignore[arg-type]

    early = _anomaly("rov1-early", onset=5.1)
    follower.handle("anomaly", encode(early))
    follower.handle("characterisation", encode(Characterisation(anomaly=early, text="x", backend="rules")))
    follower.handle("dialog", encode(_agent_turn(early)))
    assert result.anomaly is None and result.characterisation is None
    (key, reply), = bus.sent
    assert key == bus.keys.dialog_operator(session_id("rov1", early.id)) and reply.kind == "false_alarm"
    dismissed = Diagnosis(session=session_id("rov1", early.id), anomaly=early, false_alarm=True)
    follower.handle("diagnosis", encode(dismissed))
    assert result.diagnosis is None and result.transcript == []

    fault = _anomaly("rov1-fault", onset=25.1)
    follower.handle("anomaly", encode(fault))
    follower.handle("dialog", encode(_agent_turn(fault)))
    assert result.anomaly is not None and result.anomaly.id == fault.id
    assert bus.sent[-1][1].kind == "confirm" and result.turns == 1
    confirmed = Diagnosis(session=session_id("rov1", fault.id), anomaly=fault,
                          root_cause=RootCause(label="tether_snag", text="confirmed"))
    follower.handle("diagnosis", encode(confirmed))
    assert result.diagnosis is not None and result.diagnosis.session == confirmed.session


def test_a_person_at_the_terminal_judges_an_early_anomaly_for_themselves() -> None:
    result = DiveResult(Dive("a dive", "tether_snag:force=40,azimuth=160", fault_at=25.0))
    follower = Follower(result, Console(io.StringIO()), RecordingBus(), interactive=True)  # type: ignore[arg-type]
    early = _anomaly("rov1-early", onset=5.1)
    follower.handle("anomaly", encode(early))
    assert result.anomaly is not None and result.anomaly.id == early.id
