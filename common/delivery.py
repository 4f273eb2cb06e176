"""How AURA's events travel: reliable, blocking, cached for late joiners, and small enough for the tether.

An event (an anomaly, a characterisation, a dialog turn, a diagnosis, its acknowledgement, a detector
control) is published once and must not be lost, so it goes out on an advanced publisher: RELIABLE,
CongestionControl.BLOCK (a full queue slows the publisher rather than dropping the sample), with a cache of
its last samples and sequence numbers with a heartbeat. Its subscribers ask the publishers' caches on
start and whenever a publisher appears (a service that was down catches up when it comes back), recover a
gap from the cache, and count and log what could not be recovered. Telemetry stays best effort: a stale
sample is worth nothing, and the next one is 20 ms away.

Payloads above :data:`COMPRESS_ABOVE` bytes are zlib-compressed on the wire (an anomaly's raw windows:
129 kB to 15 kB); :func:`aura.common.schemas.decode` reads either form.
"""

import logging
import threading
import zlib
from collections import Counter
from collections.abc import Callable
from typing import Any

import zenoh
import zenoh.ext

from aura.common.keys import Keys

log = logging.getLogger("aura.bus")

COMPRESS_ABOVE = 4096  # bytes: below this, zlib's header and the CPU cost more than they save
COMPRESS_LEVEL = 6


def wire(data: bytes) -> bytes:
    """The bytes to put on the bus: compressed when that pays."""
    return zlib.compress(data, COMPRESS_LEVEL) if len(data) > COMPRESS_ABOVE else data


def is_event(keys: Keys, key: str) -> bool:
    """True if ``key`` (a key or a key expression) may carry events, whose loss matters."""
    try:
        asked = zenoh.KeyExpr(key)
    except zenoh.ZError:
        return False
    return any(asked.intersects(zenoh.KeyExpr(event)) for event in keys.events)


class Misses:
    """Samples that a subscriber saw it missed and could not recover, counted per key and logged."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.counts: Counter[str] = Counter()

    def add(self, key: str, source: str, count: int) -> None:
        with self._lock:
            self.counts[key] += count
        # Rare by construction (reliable links, recovery from the cache): each one is worth a line.
        log.warning("lost %d sample(s) on %s from publisher %s: not in its cache any more", count, key, source)

    @property
    def total(self) -> int:
        with self._lock:
            return sum(self.counts.values())


def event_publisher(session: zenoh.Session, key: str, history: int, heartbeat_s: float) -> Any:
    return zenoh.ext.declare_advanced_publisher(
        session, key,
        reliability=zenoh.Reliability.RELIABLE,
        congestion_control=zenoh.CongestionControl.BLOCK,
        cache=zenoh.ext.CacheConfig(max_samples=history),
        sample_miss_detection=zenoh.ext.MissDetectionConfig(heartbeat=None, sporadic_heartbeat=heartbeat_s),
        publisher_detection=True,
    )


def event_subscriber(session: zenoh.Session, key: str, on_sample: Callable[[zenoh.Sample], None],
                     misses: Misses) -> Any:
    subscriber = zenoh.ext.declare_advanced_subscriber(
        session, key, on_sample,
        history=zenoh.ext.HistoryConfig(detect_late_publishers=True),
        recovery=zenoh.ext.RecoveryConfig(periodic_queries=None, heartbeat=True),
        subscriber_detection=True,
    )

    def on_miss(miss: zenoh.ext.Miss) -> None:
        misses.add(key, str(miss.source), int(miss.nb))

    listener = subscriber.sample_miss_listener(on_miss)
    return subscriber, listener
