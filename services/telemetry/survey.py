"""What a recorded log holds, read as `aura telemetry` reads it: for `aura telemetry info` and `aura replay`.

A damaged, truncated or random file ends in counts (corrupt, unknown, implausible, off the vehicle's clock),
never in a traceback; `usable` says whether the log has a submarine whose samples a replay would publish.
"""

import queue
import threading
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

from aura.services.telemetry.assembler import Assembler
from aura.services.telemetry.config import TelemetrySettings
from aura.services.telemetry.service import _END, Reader, open_link


@dataclass
class Survey:
    path: str
    counts: dict[str, int]
    span: float  # s of recording
    jumps: int  # times the log's own stamps jumped
    system: int | None
    frame: str | None
    kinds: Counter[str] = field(default_factory=Counter)
    modes: Counter[str] = field(default_factory=Counter)

    @property
    def usable(self) -> bool:
        return self.system is not None and self.counts["samples"] > 0

    def summary(self) -> str:
        c = self.counts
        jumps = f", its clock jumping {self.jumps} times" if self.jumps else ""
        return (f"{self.path}: {c['messages']} messages over {self.span:.1f} s of recording{jumps}; vehicle system "
                f"{self.system}, frame {self.frame}; {c['bad_data']} corrupt, {c['unknown']} unknown, "
                f"{c['bad_frame']} implausible, {c['off_clock']} off the vehicle's clock, {c['reboots']} reboots; "
                f"{c['samples']} samples")


def survey(path: str) -> Survey:
    """Read the whole log (LinkError if it cannot be opened)."""
    settings = TelemetrySettings(mavlink=path, replay_speed="max")
    conn = open_link(settings)
    items: queue.Queue[Any] = queue.Queue(maxsize=10_000)  # read as it is summed up: a big log is never all held
    stop = threading.Event()
    reader = Reader(conn, items, stop, replay=True, speed=None)
    reader.start()
    asm = Assembler(settings)
    kinds: Counter[str] = Counter()
    modes: Counter[str] = Counter()
    try:
        while True:
            try:
                item = items.get(timeout=0.5)
            except queue.Empty:
                if reader.is_alive():
                    continue
                break  # the reader ended without saying so: what it read is summed up
            if item is _END:
                break
            msg, wall = item
            kinds[f"{msg.get_type()} ({msg.get_srcSystem()}/{msg.get_srcComponent()})"] += 1
            asm.feed(msg, wall)
            for _ in asm.samples():
                modes[str(asm.mode)] += 1
    finally:
        stop.set()
        reader.join(timeout=5.0)
        conn.close()
    return Survey(path, dict(asm.counts), reader.stamps.span, reader.stamps.jumps, asm.system, asm.frame, kinds,
                  modes)
