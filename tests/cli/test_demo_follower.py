"""The demo's pilot: an anomaly raised before the injected fault began is a false alarm, and the dive waits on.

With --interactive, the pilot's lines come through a thread, so the loop that reads the bus never blocks; a
conclusion asks for nothing; a piped script answers question after question, then the scripted pilot takes over."""

import io
import os
import time
from dataclasses import dataclass, field
from typing import Any

from aura.answers import Lines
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


def _turn(turn: int, kind: str = "question", check: str | None = "tether_tension") -> DialogTurn:
    return DialogTurn(t=30.0, session="rov1-a1", turn=turn, who="agent", kind=kind, text="ranked causes",
                      hypotheses=[Hypothesis(label="tether_snag", probability=0.7)], check=check)


def _follower(stdin: str) -> tuple[Follower, RecordingBus, io.StringIO]:
    out = io.StringIO()
    bus = RecordingBus()
    lines = Lines(io.StringIO(stdin))
    follower = Follower(DiveResult(Dive("a dive", "tether_snag:force=40,azimuth=170")), Console(out), bus,  # type: ignore[arg-type]
                        interactive=True, lines=lines)
    return follower, bus, out


def _poll_until(follower: Follower, condition: Any) -> None:
    deadline = time.monotonic() + 5.0
    while not condition():
        assert time.monotonic() < deadline, "the pilot's line never came through"
        follower.poll()
        time.sleep(0.01)


def test_a_question_waits_for_the_piped_line_without_blocking_and_a_conclusion_asks_nothing() -> None:
    follower, bus, out = _follower("caught_pulling\nconfirm xyz\nconfirm tether_snag\n")
    follower.dialog(_turn(0))  # returns at once: the reply comes on a later poll
    assert follower.pending is not None and bus.sent == []
    _poll_until(follower, lambda: len(bus.sent) == 1)
    reply = bus.sent[0][1]
    assert reply.kind == "answer" and reply.answer.value == "caught_pulling" and reply.turn == 1

    follower.dialog(_turn(2, check=None))
    _poll_until(follower, lambda: len(bus.sent) == 2)
    assert bus.sent[1][1].kind == "confirm" and bus.sent[1][1].confirm.label == "tether_snag"
    printed = out.getvalue()
    assert printed.count("you>") == 3  # asked again after the line it could not read
    assert "caught_pulling" in printed  # a piped line is shown, as a typed one would be

    follower.dialog(_turn(4, kind="conclusion", check=None))
    assert follower.pending is None and len(bus.sent) == 2 and out.getvalue().count("you>") == 3
    assert follower.result.turns == 2


def test_when_the_script_runs_out_the_scripted_pilot_answers_and_says_so() -> None:
    follower, bus, out = _follower("")
    follower.dialog(_turn(0))
    _poll_until(follower, lambda: len(bus.sent) == 1)
    assert "scripted pilot answers from here on" in out.getvalue()
    follower.dialog(_turn(2))
    assert follower.pending is None and len(bus.sent) == 2  # no prompt once stdin is over


def test_a_reply_never_blocks_the_bus_loop_even_with_a_terminal_that_stays_silent() -> None:
    read, write = os.pipe()
    with os.fdopen(read) as stream, os.fdopen(write, "w"):
        follower = Follower(DiveResult(Dive("a dive", "tether_snag")), Console(io.StringIO()), RecordingBus(),  # type: ignore[arg-type]
                            interactive=True, lines=Lines(stream))
        started = time.monotonic()
        follower.dialog(_turn(0))
        follower.poll()
        assert time.monotonic() - started < 0.5 and follower.pending is not None


def test_the_console_says_each_paragraph_once_numbers_replies_and_never_wraps_through_a_pipe() -> None:
    out = io.StringIO()
    console = Console(out)
    anomaly = build([("vn", 0.69, 0.35, 0.92), ("ve", -0.01, 0.16, 0.08)], anomaly_id="rov1-a1")
    paragraph = "With the sticks unchanged, the vehicle's own speed changed: " + "surge fell; " * 20
    console.anomaly(anomaly)
    console.characterisation(Characterisation(anomaly=anomaly, text=paragraph, backend="rules (deterministic)"))
    session = session_id("rov1", anomaly.id)
    opening = f"Anomaly {anomaly.id}: Agent A (rules (deterministic)) reports: {paragraph} Leading hypothesis: x."
    for who, n, kind, text in (("agent", 0, "question", opening), ("operator", 1, "context", "caught_pulling"),
                               ("agent", 1, "question", "New evidence joins."), ("operator", 2, "challenge", "ok"),
                               ("agent", 3, "conclusion", "Confirmed.")):
        console.turn(DialogTurn(t=1.0, session=session, turn=n, who=who, kind=kind, text=text))  # type: ignore[arg-type]
    printed = out.getvalue()
    assert printed.count(paragraph.rstrip()) == 1  # Agent B does not repeat Agent A
    assert "as Agent A says above. Leading hypothesis: x." in printed
    assert "(rules (deterministic))" in printed  # the backend, not eaten as markup
    labels = ["Agent B (question 1)", "operator (reply 1: context)", "Agent B (question 2)",
              "operator (reply 2: challenge)", "Agent B (conclusion)"]
    assert all(label in printed for label in labels)
    assert "north speed 92%, east speed 8%" in printed and "0.35 m/s" in printed and "cm/s" not in printed
    assert all(line.startswith(("anomaly", "   ", "Agent", "operator")) for line in printed.splitlines())


def test_a_reply_to_a_question_re_asked_while_the_conclusion_was_on_its_way_is_not_counted() -> None:
    # New evidence joined the session and agent_b asked again just before the pilot's first confirm reached it:
    # the pilot answered both questions, but the diagnosis was reached on one reply.
    bus = RecordingBus()
    result = DiveResult(Dive("a dive", "tether_snag:force=40,azimuth=160", fault_at=25.0))
    follower = Follower(result, Console(io.StringIO()), bus, interactive=False)  # type: ignore[arg-type]
    fault = _anomaly("rov1-fault", onset=25.1)
    follower.handle("anomaly", encode(fault))
    asked = _agent_turn(fault)
    follower.handle("dialog", encode(asked))
    follower.handle("dialog", encode(DialogTurn(t=asked.t, session=asked.session, turn=2, who="agent",
                                                kind="question", text="new evidence joins", check="tether_tension",
                                                hypotheses=asked.hypotheses)))
    assert result.turns == 2  # both replies sent, no diagnosis yet
    confirmed = Diagnosis(session=asked.session, anomaly=fault, turns=1,
                          root_cause=RootCause(label="tether_snag", text="confirmed"))
    follower.handle("diagnosis", encode(confirmed))
    assert result.diagnosis is not None and result.turns == 1
