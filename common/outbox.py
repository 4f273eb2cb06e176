"""A publisher's last events on disk, put again when it starts: an event outlives the process that published it.

An advanced publisher's cache (aura.common.delivery) lives in its process. An event whose every subscriber was
down when it went out is held there only, so it was lost if its publisher died before a subscriber came back
(the detector killed right after an anomaly while Agent A is down: measured in tests/e2e/test_outbox.py). A
service that keeps a ``DiskOutbox`` writes each event to it before it publishes it, and on its next start puts
the recent ones again, into a fresh cache that the subscribers coming back recover from. Readers take an event
twice without harm (an anomaly already characterised or in a session opens nothing new).
"""

import contextlib
import logging
import os
import time
from pathlib import Path
from typing import TypeVar

from aura.common.schemas import Envelope, PayloadError, decode, encode

log = logging.getLogger("aura.outbox")

E = TypeVar("E", bound=Envelope)
SUFFIX = ".event"


class DiskOutbox:
    """The last ``keep`` events, one file each in ``directory``, written (and synced) before they are published."""

    def __init__(self, directory: str | Path, keep: int = 32, replay_s: float = 600.0) -> None:
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self.keep = keep
        self.replay_s = replay_s  # wall seconds: older events are history, not news to put again
        names = sorted(self.directory.glob(f"*{SUFFIX}"))
        self._next = int(names[-1].stem) + 1 if names and names[-1].stem.isdigit() else 0

    def add(self, payload: Envelope) -> None:
        path = self.directory / f"{self._next:012d}{SUFFIX}"
        self._next += 1
        partial = path.with_name(path.name + ".partial")
        with partial.open("wb") as out:
            out.write(encode(payload))
            out.flush()
            os.fsync(out.fileno())
        partial.replace(path)
        for old in sorted(self.directory.glob(f"*{SUFFIX}"))[:-self.keep]:
            old.unlink(missing_ok=True)

    def recent(self, kind: type[E]) -> list[E]:
        """The events written within ``replay_s`` of now, oldest first; an unreadable one is skipped and said."""
        now = time.time()
        found: list[E] = []
        for path in sorted(self.directory.glob(f"*{SUFFIX}")):
            with contextlib.suppress(FileNotFoundError):
                if now - path.stat().st_mtime > self.replay_s:
                    continue
                try:
                    found.append(decode(path.read_bytes(), kind))
                except PayloadError as exc:
                    log.warning("outbox: skipped the unreadable event %s: %s", path, exc)
        return found
