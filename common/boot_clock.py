"""The vehicle's boot clock (MAVLink `time_boot_ms`), guarded against stale, replayed and forged frames.

A frame whose boot time is far behind the clock is a replayed or stale frame far more often than a reboot, and
one far ahead of it (more than the wall time since allows) is a forged or corrupt one: neither may move the
clock. A reboot (or a real jump) is accepted only on evidence: frames that go on from the new time, over at
least ``confirm_span`` of their own time, with a HEARTBEAT of the autopilot among them, while the old clock
stayed still. Live frames on the old clock refute it at once, so a stream of replayed frames mixed into a live
link never resets anything. Pure: the caller says what arrived and when (wall time, or a log's own stamps).
"""

from dataclasses import dataclass
from typing import Literal

Verdict = Literal["first", "current", "held", "new_segment"]


@dataclass
class _Candidate:
    start: float
    newest: float
    frames: int = 1
    heartbeats: int = 0


class BootClock:
    """`observe(boot_s, wall)` says what a frame's boot time is to the clock; `heartbeat()` on each autopilot
    HEARTBEAT. `newest` is the clock (the newest boot time of the current segment)."""

    def __init__(self, *, back: float = 5.0, forward: float = 60.0, confirm_frames: int = 5,
                 confirm_span: float = 0.5) -> None:
        self.back = back  # s: frames this much older than the clock are still of it (out of order)
        self.forward = forward  # s: a bigger step ahead needs as much wall time to have passed
        self.confirm_frames = confirm_frames
        self.confirm_span = confirm_span
        self.newest: float | None = None
        self.segments = 0
        self._wall = 0.0  # wall time of the newest boot time
        self._candidate: _Candidate | None = None

    def _allowed_ahead(self, wall: float) -> float:
        return max(self.forward, 2.0 * (wall - self._wall) + 5.0)

    def observe(self, boot_s: float, wall: float) -> Verdict:
        if self.newest is None:
            self.newest, self._wall, self.segments = boot_s, wall, 1
            return "first"
        if self.newest - self.back <= boot_s <= self.newest + self._allowed_ahead(wall):
            if boot_s > self.newest:
                self.newest, self._wall = boot_s, wall
                self._candidate = None  # the clock is alive: whatever looked like a restart was not one
            return "current"
        c = self._candidate
        if c is not None and c.newest - 1.0 <= boot_s <= c.newest + max(self.forward, 2.0 * (wall - self._wall)):
            c.newest = max(c.newest, boot_s)
            c.frames += 1
        else:
            c = self._candidate = _Candidate(start=boot_s, newest=boot_s)
        if c.frames >= self.confirm_frames and c.newest - c.start >= self.confirm_span and c.heartbeats:
            self.newest, self._wall = c.newest, wall
            self._candidate = None
            self.segments += 1
            return "new_segment"
        return "held"

    def heartbeat(self) -> None:
        """The autopilot's HEARTBEAT: evidence for a pending restart (a replayed stream rarely pauses the live one)."""
        if self._candidate is not None:
            self._candidate.heartbeats += 1
