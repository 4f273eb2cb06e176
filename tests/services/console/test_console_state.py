"""The console's state and page, pure: payloads in, HTML fragments out, no bus and no HTTP."""

import re
from typing import Any

import msgspec

from aura.common.commands import Say, parse
from aura.common.keys import session_id
from aura.common.schemas import Characterisation, Diagnosis, DiagnosisAck, DialogTurn, Hypothesis, RootCause
from aura.common.taxonomy import load_taxonomy
from aura.lab.fakes.examples import characterisation_for
from aura.services.console.state import ConsoleState, anomaly_item, session_item
from aura.services.console.view import Fragments, anomaly_svg, changes, item_html

TAX = load_taxonomy()


def characterised(anomaly: Any, session: str | None = None) -> Characterisation:
    c = characterisation_for("tether_snag", TAX, seed=1, anomaly_id=anomaly.id)
    return msgspec.structs.replace(c, anomaly=anomaly, session=session)


def agent(session: str, turn: int, kind: str = "question", check: str | None = "tether_tension",
          text: str = "Please check the tether.") -> DialogTurn:
    hyps = [Hypothesis(label="tether_snag", probability=0.7, evidence=["the outputs part from the twin's"]),
            Hypothesis(label="entanglement_drag", probability=0.3)]
    return DialogTurn(session=session, turn=turn, who="agent", kind=kind, text=text,  # type: ignore[arg-type]
                      hypotheses=hyps, check=check if kind == "question" else None, t=100.0)


def test_an_anomaly_waits_alone_then_moves_into_the_session_it_opened(anomaly_with_window: Any) -> None:
    state = ConsoleState(TAX)
    anomaly = anomaly_with_window("tether_snag", 1, anomaly_id="a1")
    sid = session_id(anomaly.vehicle, anomaly.id)
    fragments = Fragments()

    assert state.on_anomaly(anomaly) and not state.on_anomaly(anomaly)
    assert state.live() == anomaly_item("a1")
    before = fragments.snapshot(state)
    assert 'data-anomaly="a1"' in before["fragments"][anomaly_item("a1")]

    state.on_characterisation(characterised(anomaly))
    assert state.live() == anomaly_item("a1")  # no session yet: Agent A's words under the anomaly
    assert "Agent A" in fragments.snapshot(state)["fragments"][anomaly_item("a1")]

    state.on_turn(agent(sid, 0))
    after = fragments.snapshot(state)
    assert state.live() == session_item(sid) and state.items() == [session_item(sid)]
    sent = changes(before["fragments"], after)
    assert sent["drop"] == [anomaly_item("a1")] and session_item(sid) in sent["set"]
    page = after["fragments"][session_item(sid)]
    assert 'data-anomaly="a1"' in page and "Agent A" in page and f'data-turn="{sid}:agent:0"' in page


def test_the_agent_first_and_a_joining_anomaly(anomaly_with_window: Any) -> None:
    state = ConsoleState(TAX)
    first = anomaly_with_window("tether_snag", 1, anomaly_id="a1")
    sid = session_id(first.vehicle, first.id)
    state.on_turn(agent(sid, 0))  # agent_b's turn can come before the anomaly: another publisher
    state.on_anomaly(first)
    assert state.session_of["a1"] == sid

    second = anomaly_with_window("tether_snag", 2, anomaly_id="a2", t=130.0)
    state.on_characterisation(characterised(second, session=sid))  # Agent A saw the session open: it joins
    assert state.session_of["a2"] == sid and state.items() == [session_item(sid)]
    assert item_html(state, session_item(sid)).count("data-anomaly=") == 2

    state.on_turn(agent(sid, 2, kind="conclusion"))
    third = anomaly_with_window("tether_snag", 3, anomaly_id="a3", t=200.0)
    state.on_characterisation(characterised(third, session=sid))  # concluded: a session of its own
    assert state.awaited["a3"] == session_id("rov1", "a3")
    assert state.live() == anomaly_item("a3")


def test_the_buttons_speak_the_operators_words_and_only_while_open(anomaly_with_window: Any) -> None:
    state = ConsoleState(TAX)
    anomaly = anomaly_with_window("tether_snag", 1, anomaly_id="a1")
    sid = session_id(anomaly.vehicle, anomaly.id)
    state.on_anomaly(anomaly)
    state.on_turn(agent(sid, 0))
    page = item_html(state, session_item(sid))
    lines = re.findall(r'data-line="([^"]+)"', page)
    answers = [f"answer tether_tension {a}" for a in TAX.check("tether_tension").answers]
    assert set(answers) <= set(lines)
    assert {"confirm tether_snag", "reject tether_snag", "confirm entanglement_drag", "false alarm"} <= set(lines)
    for line in lines:  # every button is a line `aura operator` takes, meaning what it says
        command = parse(line, TAX, "tether_tension")
        assert isinstance(command, Say), line
        assert command.kind == line.split()[0].replace("false", "false_alarm"), line
    assert re.search(r'class="bar"><span style="width:70\.0%"', page)

    state.on_turn(DialogTurn(session=sid, turn=1, who="operator", kind="answer", text="tether_tension = slack",
                             answer=parse("answer tether_tension slack", TAX).answer))  # type: ignore[union-attr]
    state.on_turn(agent(sid, 2, kind="conclusion", text="Confirmed by the operator."))
    page = item_html(state, session_item(sid))
    assert "data-line" not in page  # concluded: nothing to click
    assert "pilot · reply 1 · answer" in page


def test_the_lesson_and_what_memory_did_with_it(anomaly_with_window: Any) -> None:
    state = ConsoleState(TAX)
    anomaly = anomaly_with_window("tether_snag", 1, anomaly_id="a1")
    sid = session_id(anomaly.vehicle, anomaly.id)
    state.on_turn(agent(sid, 0))
    diagnosis = Diagnosis(session=sid, anomaly=anomaly, seq=5, turns=1,
                          root_cause=RootCause(label="tether_snag", text="Tether snag"),
                          corrected_characterisation="Look at the tether first when the outputs part.")
    assert state.on_diagnosis(diagnosis) and not state.on_diagnosis(diagnosis)  # agent_b resends it
    assert state.session_of["a1"] == sid  # the console never saw the anomaly: the diagnosis carries it
    page = item_html(state, session_item(sid))
    assert "Look at the tether first" in page and "awaiting memory" in page and "After 1 reply" in page
    state.on_ack(DiagnosisAck(session=sid, case_id="case-7", stored=True), sid)
    assert "stored in memory as case <code>case-7</code>" in item_html(state, session_item(sid))
    state.on_ack(DiagnosisAck(session=sid, stored=False, error="disk full"), sid)
    assert "did not store it: disk full" in item_html(state, session_item(sid))


def test_text_from_the_bus_is_shown_not_run(anomaly_with_window: Any) -> None:
    state = ConsoleState(TAX)
    sid = "rov1-a1"
    hostile = '<script>alert(1)</script> <img src=x onerror="x()"> \x1b[2J\x1b]0;title\x07 done'
    state.on_turn(agent(sid, 0, text=hostile))
    page = item_html(state, session_item(sid))
    assert "<script>" not in page and "<img" not in page and "\x1b" not in page and "\x07" not in page
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in page and "done" in page
    bad = anomaly_with_window("tether_snag", 1, anomaly_id='a"><b>x')
    assert '"><b>' not in anomaly_svg(bad) and "&quot;&gt;&lt;b&gt;" in anomaly_svg(bad)


def test_an_item_is_drawn_again_only_when_it_changed(anomaly_with_window: Any) -> None:
    state = ConsoleState(TAX)
    for n in range(3):
        state.on_turn(agent(f"rov1-s{n}", 0))
    fragments = Fragments()
    one = fragments.snapshot(state)["fragments"]
    state.on_turn(DialogTurn(session="rov1-s1", turn=1, who="operator", kind="context", text="it leans"))
    two = fragments.snapshot(state)["fragments"]
    assert two[session_item("rov1-s0")] is one[session_item("rov1-s0")]  # the same string: not drawn again
    assert two[session_item("rov1-s1")] != one[session_item("rov1-s1")]
    assert set(changes(one, fragments.snapshot(state))["set"]) == {session_item("rov1-s1")}  # the list is as it was
    assert state.on_health("agent_b", up=True) and not state.on_health("agent_b", up=True)
    assert 'class="svc up" title="agent_b"' in fragments.snapshot(state)["fragments"]["header"]


def test_the_picture_draws_the_channels_that_moved_against_the_twin(anomaly_with_window: Any) -> None:
    anomaly = anomaly_with_window("tether_snag", 1, anomaly_id="a1")
    svg = anomaly_svg(anomaly)
    top = sorted(anomaly.contributions, key=anomaly.contributions.__getitem__, reverse=True)[:4]
    assert re.findall(r'data-channel="([^"]+)"', svg) == top
    assert svg.count('class="real"') >= 5 and svg.count('class="twin"') >= 4  # 4 channels and MD², twin dashed
    assert 'class="threshold"' in svg and 'class="onset"' in svg
    held = msgspec.structs.replace(anomaly, test="hold")
    assert 'class="threshold"' not in anomaly_svg(held) and "raised by the hold test" in anomaly_svg(held)
    bare = msgspec.structs.replace(anomaly, window_real=[], window_twin=[], trace=[])
    assert "no picture" in anomaly_svg(bare)
    # The vehicle's line leaves the twin's after onset: the last point of the vehicle's north velocity is lower.
    panel = svg.split('data-channel="vn"')[1].split("</g>")[0]
    real = re.search(r'class="real" points="([^"]+)"', panel)
    twin = re.search(r'class="twin" points="([^"]+)"', panel)
    assert real and twin
    y_real, y_twin = float(real.group(1).split()[-1].split(",")[1]), float(twin.group(1).split()[-1].split(",")[1])
    assert y_real > y_twin + 20  # SVG's y grows downwards: the vehicle is slower than its twin


def test_the_card_says_which_test_raised_the_anomaly(anomaly_with_window: Any) -> None:
    from aura.services.console.view import anomaly_card

    anomaly = anomaly_with_window("thruster_failure", 1, anomaly_id="a1")
    said = {test: anomaly_card(msgspec.structs.replace(anomaly, test=test), picture=lambda _: "")
            for test in ("residual", "hold", "outputs")}
    assert "vehicle and twin parted" in said["residual"]
    assert "the settled velocity changed under unchanged sticks" in said["hold"]
    assert "the autopilot's outputs stepped under unchanged sticks" in said["outputs"]
