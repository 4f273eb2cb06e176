"""`aura twin` on the bus: `<root>/telemetry/real` in, `<root>/telemetry/twin` out, one for one.

The thin adapter around :class:`~aura.services.twin.core.Twin`: decode, predict, publish. A payload
that cannot be read, or one that is not the real vehicle's, gets one throttled log line and is
skipped. The twin's statistics are logged once a minute of wall time.
"""

import logging
import threading
import time
from collections import deque
from collections.abc import Callable

from aura.common.bus import Bus, Inbox, Message, open_bus
from aura.common.config import BusConfig
from aura.common.logs import Throttled
from aura.common.schemas import Envelope, PayloadError, Telemetry, decode
from aura.common.service import run_loop
from aura.common.vehicle import VehicleParams
from aura.services.twin.config import TwinSettings
from aura.services.twin.core import Twin

log = logging.getLogger("aura.twin")
SERVICE = "twin"
STATUS_EVERY = 60.0  # s of wall time between status lines


class Handler:
    """One message in, at most one twin sample out through `publish`; keeps the last latencies (s)."""

    def __init__(self, twin: Twin, publish: Callable[[Telemetry], None], log_interval: float = 30.0) -> None:
        self.twin = twin
        self.publish = publish
        self.latencies: deque[float] = deque(maxlen=10_000)
        self._warn = Throttled(log, log_interval)
        self._next_status = time.monotonic() + STATUS_EVERY

    def __call__(self, message: Message) -> None:
        start = time.perf_counter()
        try:
            real = decode(message.payload, Telemetry)
        except PayloadError as exc:
            self.twin.stats["bad:payload"] += 1
            self._warn.warning("payload", "ignored a payload on %s: %s", message.key, exc)
            return
        if real.source != "real":
            self.twin.stats["bad:source"] += 1
            self._warn.warning("source", "ignored a %s sample on %s: the twin flies on the real vehicle's",
                               real.source, message.key)
            return
        predicted = self.twin.predict(real)
        if predicted is not None:
            self.publish(predicted)
            self.latencies.append(time.perf_counter() - start)

    def status(self, now: float) -> None:
        if now < self._next_status:
            return
        self._next_status = now + STATUS_EVERY
        stats = ", ".join(f"{k} {v}" for k, v in sorted(self.twin.stats.items()))
        log.info("twin %s (%s): %s", self.twin.params.name, self.twin.policy, stats or "no samples yet")


def publisher(bus: Bus) -> Callable[[Telemetry], None]:
    def publish(sample: Envelope) -> None:
        assert isinstance(sample, Telemetry)
        sample.seq = bus.next_seq()
        bus.put(bus.keys.telemetry_twin, sample)

    return publish


def serve(bus_config: BusConfig, settings: TwinSettings, params: VehicleParams, stop: threading.Event) -> None:
    """Run the twin until `stop` is set."""
    twin = Twin(params, settings)
    inbox = Inbox()
    with open_bus(bus_config, SERVICE) as bus:
        handler = Handler(twin, publisher(bus), settings.log_interval)
        bus.subscribe(bus.keys.telemetry_real, inbox, tag="real")
        log.info("twin of %s (%s, %s input, re-anchoring %s): %s → %s", params.name, params.frame,
                 settings.input, twin.policy, bus.keys.telemetry_real, bus.keys.telemetry_twin)
        run_loop(inbox, handler, stop, log, tick=handler.status, tick_interval=1.0)
        if inbox.dropped:
            log.warning("dropped %d real samples the twin could not keep up with", inbox.dropped)
