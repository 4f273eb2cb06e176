"""An operator turn agent_b cannot take is answered, once, with why: its sender stops resending and learns it."""

import msgspec

from aura.common.schemas import DialogTurn, decode, encode
from aura.common.sessions import Sessions, Unanswered, answered
from aura.common.taxonomy import load_taxonomy
from aura.lab.fakes.examples import characterisation_for
from aura.services.agent_b.backend import RulesReasoner
from aura.services.agent_b.dialog import Dialogs, RamSessionStore
from aura.services.agent_b.refusals import MAX_PER_STATE


def dialogs() -> Dialogs:
    return Dialogs(load_taxonomy(), RulesReasoner(), lambda _t, _k: [], RamSessionStore())


def opened(d: Dialogs) -> DialogTurn:
    [turn] = d.on_characterisation(characterisation_for("tether_snag", load_taxonomy())).turns
    return turn


def too_long(session: str, turn: int) -> bytes:
    """A turn no reader takes (its text over the operator's limit), as a client outside AURA might send it."""
    return msgspec.msgpack.encode({"schema": "aura.dialog/1", "session": session, "turn": turn, "who": "operator",
                                   "kind": "context", "text": "x" * 100_000})


def test_an_unreadable_turn_in_an_open_session_is_answered_in_the_dialog_once() -> None:
    d = dialogs()
    first = opened(d)
    sid = first.session
    client = Sessions()
    client.add(first)
    sent = DialogTurn(session=sid, turn=first.turn + 1, who="operator", kind="context", text="x")  # what it sent
    [reply] = d.refuse(sid, too_long(sid, sent.turn), "the operator's text is over 2000 characters").turns
    assert reply.who == "agent" and reply.refused == sent.turn and reply.kind in ("question", "hypotheses")
    assert "could not take your turn 1" in reply.text and "2000 characters" in reply.text
    assert reply.hypotheses  # the dialog goes on: the agent restates where it stands
    assert d.sessions[sid].transcript[-1] == reply  # recorded: a late client sees it in the history
    client.add(decode(encode(reply), DialogTurn))
    assert answered(client, sent)  # the client stops resending
    assert not d.refuse(sid, too_long(sid, sent.turn), "again").turns  # the same turn resent: answered once
    # the next good turn is numbered after the refusal and taken as usual
    good = DialogTurn(session=sid, turn=client.next_turn(sid), who="operator", kind="context", text="taut line")
    [after] = d.on_operator(good).turns
    assert after.turn == good.turn + 1 and after.refused is None


def test_a_turn_for_an_unknown_or_a_concluded_session_gets_a_conclusion_saying_so() -> None:
    d = dialogs()
    first = opened(d)
    sid = first.session
    stray = DialogTurn(session="s-none", turn=3, who="operator", kind="context", text="hello?")
    [reply] = d.on_operator(stray).turns
    assert reply.kind == "conclusion" and reply.refused == 3 and reply.turn == 4
    assert "no session 's-none'" in reply.text and sid in reply.text  # and which sessions are open
    assert "s-none" not in d.sessions  # nothing opened by it
    pending = Unanswered(every=1.0)
    client = Sessions()
    pending.add(stray, now=0.0)
    client.add(reply)
    assert pending.due(client, now=5.0) == ([], []) and not pending.items  # nothing sent again
    d.on_operator(DialogTurn(session=sid, turn=1, who="operator", kind="false_alarm"))
    late = DialogTurn(session=sid, turn=2, who="operator", kind="context", text="one more thing")
    [closed] = d.on_operator(late).turns
    assert closed.kind == "conclusion" and closed.refused == 2 and "concluded (false alarm)" in closed.text
    assert d.sessions[sid].transcript[-1].kind == "conclusion" and d.sessions[sid].transcript[-1].refused is None


def test_a_flood_of_bad_turns_gets_a_bounded_number_of_answers() -> None:
    d = dialogs()
    sid = opened(d).session
    answers = sum(len(d.refuse(sid, too_long(sid, n), "too long").turns) for n in range(10_000))
    assert answers == MAX_PER_STATE
    garbage = sum(len(d.refuse("flood", bytes([n % 256]) * n, "noise").turns) for n in range(2_000))
    assert garbage == 1  # no turn number to tell them apart: one answer for the unknown session
    assert not d.refuse(sid, msgspec.msgpack.encode({"who": "agent", "turn": 1}), "an agent's").turns
