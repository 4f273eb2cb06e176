"""The dialog as a client sees it (`aura operator`, `aura console`): every turn once and in order, and what was
sent and is not answered yet. Pure: the clients move the payloads on and off the bus."""

from collections.abc import Iterable
from dataclasses import dataclass

from aura.common.backoff import Backoff, Retries
from aura.common.schemas import DialogTurn


class Sessions:
    """Every turn seen, from live samples or a history query, once each and in order."""

    def __init__(self) -> None:
        self._turns: dict[str, dict[tuple[str, int], DialogTurn]] = {}

    def add(self, turn: DialogTurn) -> bool:
        """True if the turn is new to us."""
        turns = self._turns.setdefault(turn.session, {})
        key = (turn.who, turn.turn)
        if key in turns:
            return False
        turns[key] = turn
        return True

    def ids(self) -> list[str]:
        return sorted(self._turns, key=lambda s: min((t.t for t in self._turns[s].values()), default=0.0))

    def ordered(self, session: str) -> list[DialogTurn]:
        return sorted(self._turns.get(session, {}).values(), key=lambda t: (t.turn, t.who != "agent"))

    def last_agent(self, session: str) -> DialogTurn | None:
        agent = [t for t in self.ordered(session) if t.who == "agent"]
        return agent[-1] if agent else None

    def is_open(self, session: str) -> bool:
        last = self.last_agent(session)
        return last is not None and last.kind != "conclusion"

    def open_ids(self) -> list[str]:
        return [s for s in self.ids() if self.is_open(s)]

    def next_turn(self, session: str) -> int:
        return max((t.turn for t in self.ordered(session)), default=-1) + 1

    def vehicle_time(self, session: str) -> float:
        return max((t.t for t in self.ordered(session)), default=0.0)


    def learned_labels(self, known: Iterable[str]) -> tuple[str, ...]:
        """Labels the agent used that ``known`` lacks: causes operators taught it."""
        labels = {h.label for s in self.ids() for t in self.ordered(s) for h in t.hypotheses}
        return tuple(sorted(labels - set(known)))


@dataclass
class Pending:
    turn: DialogTurn
    since: float
    told: bool = False  # the operator was told it is slow


class Unanswered:
    """The operator's turns sent and not answered yet, each sent again every ``every`` s until the agent answers
    or the session closes (the agent counts a repeated turn once); past ``slow`` s the operator is told, once."""

    def __init__(self, every: float = 2.0, slow: float = 60.0) -> None:
        self.slow = slow
        self.items: list[Pending] = []
        self.resends: Retries[tuple[str, int]] = Retries(Backoff(every, factor=1.0))  # (session, turn)

    def add(self, turn: DialogTurn, now: float) -> None:
        self.items.append(Pending(turn, since=now))
        self.resends.add((turn.session, turn.turn), now, first_at=now + self.resends.backoff.initial)

    def __len__(self) -> int:
        return len(self.items)

    def due(self, sessions: Sessions, now: float) -> tuple[list[DialogTurn], list[DialogTurn]]:
        """What to send again now, and what has just become slow (to be said to the operator once)."""
        slow: list[DialogTurn] = []
        still = []
        for item in self.items:
            if answered(sessions, item.turn) or not sessions.is_open(item.turn.session):
                self.resends.done((item.turn.session, item.turn.turn))
                continue
            if now - item.since > self.slow and not item.told:
                item.told = True
                slow.append(item.turn)
            still.append(item)
        self.items = still
        by_key = {(item.turn.session, item.turn.turn): item.turn for item in still}
        resend = [by_key[key] for key in self.resends.due(now)]
        return resend, slow


def answered(sessions: Sessions, sent: DialogTurn) -> bool:
    """The agent spoke after ``sent``, or said it could not take it (``refused``)."""
    last = sessions.last_agent(sent.session)
    if last is not None and last.turn > sent.turn:
        return True
    return any(t.who == "agent" and t.refused == sent.turn for t in sessions.ordered(sent.session))
