"""A client's view of the dialog: each turn once, and the replies sent again until the agent answers (pure)."""

from aura.common.schemas import DialogTurn, Hypothesis
from aura.common.sessions import Sessions, Unanswered, answered


def turn(session: str, n: int, who: str, kind: str, label: str = "tether_snag") -> DialogTurn:
    hyps = [Hypothesis(label=label, probability=0.6)] if who == "agent" else []
    return DialogTurn(session=session, turn=n, who=who, kind=kind, text="x", hypotheses=hyps)  # type: ignore[arg-type]


def test_a_reply_is_sent_again_until_answered_and_said_slow_once() -> None:
    sessions = Sessions()
    assert sessions.add(turn("s1", 0, "agent", "question")) and not sessions.add(turn("s1", 0, "agent", "question"))
    mine = turn("s1", 1, "operator", "context")
    sessions.add(mine)
    pending = Unanswered(every=2.0, slow=10.0)
    pending.add(mine, now=0.0)
    assert pending.due(sessions, 1.0) == ([], [])
    assert pending.due(sessions, 2.5) == ([mine], [])
    assert pending.due(sessions, 3.0) == ([], [])  # not again before another `every`
    assert pending.due(sessions, 11.0) == ([mine], [mine]) and len(pending) == 1  # slow: said, and still sent
    assert pending.due(sessions, 13.5) == ([mine], [])  # said once only
    sessions.add(turn("s1", 2, "agent", "question"))
    assert pending.due(sessions, 16.0) == ([], []) and len(pending) == 0

    pending.add(mine, now=20.0)
    assert answered(sessions, mine) and pending.due(sessions, 30.0) == ([], []) and len(pending) == 0


def test_nothing_is_sent_again_to_a_concluded_session_and_taught_labels_are_known() -> None:
    sessions = Sessions()
    sessions.add(turn("s2", 0, "agent", "question", label="camera_flooded"))
    reply = DialogTurn(session="s2", turn=1, who="operator", kind="context", text="it is flooded")
    pending = Unanswered(every=1.0)
    pending.add(reply, now=0.0)
    sessions.add(turn("s2", 1, "agent", "conclusion"))  # another client's confirm ended it
    assert pending.due(sessions, 5.0) == ([], []) and not sessions.is_open("s2")
    assert sessions.learned_labels(("tether_snag",)) == ("camera_flooded",)
