"""What the pilot's ground station is told, as MAVLink STATUSTEXT: the pure part of the bridge.

A payload becomes a :class:`Notice` (a severity and one line of text); a notice becomes the chunks MAVLink 2
carries it in (50 bytes each, tied by ``id`` and numbered by ``chunk_seq``); an :class:`Outbox` lets them out no
faster than a token bucket allows, in order, so a burst never floods the pilot's link and nothing is dropped
until the backlog is full.
"""

import unicodedata
from collections import OrderedDict, deque
from dataclasses import dataclass

from aura.common.schemas import Anomaly, Characterisation, Diagnosis
from aura.common.words import shares

# MAV_SEVERITY: what QGroundControl and Cockpit colour and, from CRITICAL up, pop up. AURA is advisory: an
# anomaly is a warning, never an emergency; what the agents think is a notice; a false alarm is information.
WARNING, NOTICE, INFO = 4, 5, 6
TEXT_BYTES = 50  # STATUSTEXT.text is char[50]
MAX_CHUNKS = 4  # a longer line is cut with an ellipsis: a status line, not a report


@dataclass(frozen=True)
class Notice:
    severity: int
    text: str


@dataclass(frozen=True)
class Chunk:
    severity: int
    text: bytes
    id: int  # 0: the whole text in one message
    seq: int


def ascii_text(text: str) -> str:
    """What a 50-byte char field can carry and every ground station can show: MD² → MD2, µs → us."""
    folded = unicodedata.normalize("NFKD", text.replace("µ", "u").replace("—", "-"))
    return folded.encode("ascii", "ignore").decode("ascii")


def chunks(notice: Notice, message_id: int) -> list[Chunk]:
    """A notice in STATUSTEXT chunks: one with id 0 when it fits, else chunks sharing ``message_id``.

    A receiver knows the text is whole at a chunk shorter than 50 bytes, so a text of an exact multiple of 50
    ends with an empty chunk (the MAVLink 2 convention QGroundControl and MAVProxy follow).
    """
    data = ascii_text(notice.text).encode("ascii")
    limit = TEXT_BYTES * MAX_CHUNKS - 1
    if len(data) > limit:
        data = data[: limit - 3].rstrip() + b"..."
    if len(data) <= TEXT_BYTES:  # id 0 says it is whole, even at 50 bytes
        return [Chunk(notice.severity, data, 0, 0)]
    parts = [data[i:i + TEXT_BYTES] for i in range(0, len(data), TEXT_BYTES)]
    if len(parts[-1]) == TEXT_BYTES:
        parts.append(b"")
    return [Chunk(notice.severity, part, message_id, seq) for seq, part in enumerate(parts)]


class Outbox:
    """Chunks in order of arrival, let out by a token bucket of ``rate`` per second holding up to ``burst``."""

    def __init__(self, rate: float, burst: int, backlog: int) -> None:
        self.rate, self.burst, self.backlog = rate, burst, backlog
        self._tokens = float(burst)
        self._last: float | None = None
        self._queue: deque[Chunk] = deque()
        self._next_id = 0
        self.dropped = 0  # chunks that went when the backlog was full
        self.sent = 0

    def add(self, notice: Notice) -> None:
        self._next_id = self._next_id % 65535 + 1  # 1..65535: 0 means "not chunked"
        for chunk in chunks(notice, self._next_id):
            if len(self._queue) >= self.backlog:
                self._queue.popleft()
                self.dropped += 1
            self._queue.append(chunk)

    def _refill(self, now: float) -> None:
        if self._last is not None:
            self._tokens = min(float(self.burst), self._tokens + (now - self._last) * self.rate)
        self._last = now

    def take(self, now: float) -> list[Chunk]:
        """The chunks that may go now (``now``: a monotonic clock, s)."""
        self._refill(now)
        out: list[Chunk] = []
        while self._queue and self._tokens >= 1.0:
            out.append(self._queue.popleft())
            self._tokens -= 1.0
        self.sent += len(out)
        return out

    def wait(self, now: float) -> float | None:
        """Seconds until the next chunk may go; None when nothing waits."""
        if not self._queue:
            return None
        self._refill(now)
        return max(0.0, (1.0 - self._tokens) / self.rate)

    def __len__(self) -> int:
        return len(self._queue)


class Notices:
    """Payloads to notices, each anomaly, characterisation and diagnosis said once (agent_b resends diagnoses
    until memory acknowledges them; a republished anomaly is the same anomaly)."""

    def __init__(self, prefix: str = "AURA", remember: int = 1000) -> None:
        self.prefix = prefix
        self.remember = remember
        self._said: OrderedDict[str, None] = OrderedDict()

    def _first(self, key: str) -> bool:
        if key in self._said:
            return False
        self._said[key] = None
        while len(self._said) > self.remember:
            self._said.popitem(last=False)
        return True

    def anomaly(self, anomaly: Anomaly) -> Notice | None:
        if not self._first(f"anomaly/{anomaly.vehicle}/{anomaly.id}"):
            return None
        where = shares(anomaly.contributions) or "several channels"
        return Notice(WARNING, f"{self.prefix}: anomaly {anomaly.id}: vehicle unlike its twin in {where}")

    def characterisation(self, characterisation: Characterisation) -> Notice | None:
        anomaly = characterisation.anomaly
        if not self._first(f"characterisation/{anomaly.vehicle}/{anomaly.id}"):
            return None
        suspected = characterisation.suspected
        if suspected is None:
            return Notice(NOTICE, f"{self.prefix}: no cause suspected yet for {anomaly.id}; see the dialog")
        check = f"; check {characterisation.check}" if characterisation.check else ""
        return Notice(NOTICE, f"{self.prefix}: suspects {suspected.label} ({suspected.confidence:.0%}){check}")

    def diagnosis(self, diagnosis: Diagnosis) -> Notice | None:
        if not self._first(f"diagnosis/{diagnosis.session}"):
            return None
        if diagnosis.false_alarm or diagnosis.root_cause is None:
            return Notice(INFO, f"{self.prefix}: anomaly {diagnosis.anomaly.id} was a false alarm")
        cause = diagnosis.root_cause
        turns = f" after {diagnosis.turns} turn{'s' if diagnosis.turns != 1 else ''}"
        return Notice(NOTICE, f"{self.prefix}: confirmed {cause.label}{turns}: {cause.text}")
