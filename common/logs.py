"""Logging set-up, and a throttle so that a stream of bad input gives one clear line, not a flood."""

import logging
import time

FORMAT = "%(asctime)s %(levelname)-7s %(name)s: %(message)s"


def setup_logging(level: str | int = "INFO") -> None:
    logging.basicConfig(level=level, format=FORMAT, force=True)


class Throttled:
    """Logs the first occurrence of each kind of problem, then at most one summary every ``interval`` s."""

    def __init__(self, logger: logging.Logger, interval: float = 30.0) -> None:
        self._logger = logger
        self._interval = interval
        self._last: dict[str, float] = {}
        self._suppressed: dict[str, int] = {}

    def warning(self, kind: str, message: str, *args: object) -> bool:
        """Log ``message`` unless ``kind`` was logged less than ``interval`` ago; True if it was logged."""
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
