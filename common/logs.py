"""Logging set-up, and a throttle so that a stream of bad input gives one clear line, not a flood."""

import logging
import time
import weakref
from collections import Counter
from typing import ClassVar

from aura.common.text import printable

FORMAT = "%(asctime)s %(levelname)-7s %(name)s: %(message)s"


class PrintableFormatter(logging.Formatter):
    """Log lines with control and escape sequences shown, not obeyed: a log quotes what came off the bus."""

    def format(self, record: logging.LogRecord) -> str:
        return printable(super().format(record))


def setup_logging(level: str | int = "INFO") -> None:
    logging.basicConfig(level=level, format=FORMAT, force=True)
    for handler in logging.getLogger().handlers:
        handler.setFormatter(PrintableFormatter(FORMAT))


class Throttled:
    """Logs the first occurrence of each kind of problem, then at most one summary every ``interval`` s."""

    _every: ClassVar["weakref.WeakSet[Throttled]"] = weakref.WeakSet()

    def __init__(self, logger: logging.Logger, interval: float = 30.0) -> None:
        self._logger = logger
        self._interval = interval
        self._last: dict[str, float] = {}
        self._suppressed: dict[str, int] = {}
        self.totals: Counter[str] = Counter()  # every occurrence, logged or not
        Throttled._every.add(self)

    @classmethod
    def tally(cls) -> Counter[str]:
        """Every problem counted so far by every throttle of this process, by kind (a service's drop counter)."""
        out: Counter[str] = Counter()
        for throttle in list(cls._every):
            out.update(throttle.totals)
        return out

    def warning(self, kind: str, message: str, *args: object) -> bool:
        """Log ``message`` unless ``kind`` was logged less than ``interval`` ago; True if it was logged."""
        self.totals[kind] += 1
        now = time.monotonic()
        last = self._last.get(kind)
        if last is not None and now - last < self._interval:
            self._suppressed[kind] = self._suppressed.get(kind, 0) + 1
            return False
        suppressed = self._suppressed.pop(kind, 0)
        suffix = f" ({suppressed} more like this since the last report)" if suppressed else ""
        self._logger.warning(message + suffix, *args)
        self._last[kind] = now
        return True

    def count(self, kind: str) -> int:
        return self._suppressed.get(kind, 0)
