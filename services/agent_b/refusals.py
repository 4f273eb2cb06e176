"""Operator turns agent_b cannot take, answered: the sender learns why and stops resending.

A client resends a turn until the agent answers it (`aura.common.sessions.answered`). A turn agent_b refuses
(unreadable, for a session it does not know, or for one already concluded) used to be logged only, so a client
outside AURA's own (which check before they send) went on resending it and never learned why. Now it gets an
agent turn that names it (``refused``) and says why: in an open session a turn of the dialog like any other,
recorded; for an unknown or a concluded session a conclusion that is not recorded, since there is no dialog to
add it to. Each refusal is given once per turn, and a flood of bad turns gets a bounded number of answers.
"""

from collections import OrderedDict
from collections.abc import Hashable

import msgspec

from aura.common.schemas import DialogTurn, PayloadError, inflated

MAX_PER_STATE = 8  # answers a session gives to refused turns before it moves on (each later one: logged only)
REMEMBERED = 1024  # refusals remembered, so that a resent turn is answered once


class Sender(msgspec.Struct):
    """What can be read of a turn that cannot be taken: whose and which, if anything."""

    session: str | None = None
    turn: int | None = None
    who: str | None = None
    vehicle: str | None = None


_sender = msgspec.msgpack.Decoder(Sender)


def sender_of(data: bytes) -> Sender:
    """The session, turn number and author of an unreadable turn, as far as they can be read."""
    try:
        found = _sender.decode(inflated(data))
    except (msgspec.DecodeError, msgspec.ValidationError, RecursionError, PayloadError):
        return Sender()
    if found.turn is not None and not 0 <= found.turn < 2**31:
        found.turn = None
    return found


class Refusals:
    """Which refusals were given: each (session, turn, state) once, at most MAX_PER_STATE per session state."""

    def __init__(self) -> None:
        self._given: OrderedDict[Hashable, None] = OrderedDict()
        self._per_state: OrderedDict[Hashable, int] = OrderedDict()

    def allow(self, session: str, turn: int | None, state: int) -> bool:
        key = (session, turn, state)
        if key in self._given or self._per_state.get((session, state), 0) >= MAX_PER_STATE:
            return False
        self._remember(self._given, key, None)
        self._remember(self._per_state, (session, state), self._per_state.get((session, state), 0) + 1)
        return True

    @staticmethod
    def _remember(table: "OrderedDict[Hashable, int] | OrderedDict[Hashable, None]", key: Hashable,
                  value: int | None) -> None:
        table[key] = value  # type: ignore[assignment]
        table.move_to_end(key)
        while len(table) > REMEMBERED:
            table.popitem(last=False)


def closed_reply(session: str, number: int, refused: int | None, why: str, *, vehicle: str, t: float) -> DialogTurn:
    """The answer to a turn for a session with no dialog to add it to: a conclusion, not recorded."""
    which = f"your turn {refused}" if refused is not None else "your message"
    return DialogTurn(vehicle=vehicle, t=t, session=session, turn=number, who="agent", kind="conclusion",
                      text=f"{which[0].upper()}{which[1:]} was not taken: {why}", refused=refused)
