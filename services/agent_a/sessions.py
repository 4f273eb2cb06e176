"""Which vehicles have a dialog open: read from Agent B's turns, so a new anomaly can join that session."""

from collections import OrderedDict

from aura.common.schemas import DialogTurn


class OpenSessions:
    """The open session per vehicle, as the agent's turns on ``<root>/dialog/*/agent`` show it."""

    def __init__(self, limit: int = 1000) -> None:
        self._open: OrderedDict[str, str] = OrderedDict()  # vehicle -> session
        self._closed: OrderedDict[str, None] = OrderedDict()
        self._limit = limit

    def on_turn(self, turn: DialogTurn) -> None:
        if turn.who != "agent":
            return
        if turn.kind == "conclusion":
            self._closed[turn.session] = None
            if self._open.get(turn.vehicle) == turn.session:
                del self._open[turn.vehicle]
        elif turn.session not in self._closed:
            self._open[turn.vehicle] = turn.session
            self._open.move_to_end(turn.vehicle)
        while len(self._closed) > self._limit:
            self._closed.popitem(last=False)
        while len(self._open) > self._limit:
            self._open.popitem(last=False)

    def for_vehicle(self, vehicle: str) -> str | None:
        return self._open.get(vehicle)
