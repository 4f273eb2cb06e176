"""`aura detector` on the bus: both telemetry keys and `<root>/detector/control` in, `<root>/anomaly` out.

The thin adapter around :class:`~aura.services.detector.detector.Detector`: decode, pair real and
twin samples on `t`, step the detector, publish each event. Bad input (a payload that cannot be read,
a sample on the wrong key, a twin sample with no real partner, a mark for an unknown event) gets one
throttled log line and changes nothing. The adapted state is saved on the way out.
"""

import logging
import threading
import time
from collections import Counter
from collections.abc import Callable

from aura.common.bus import Inbox, Message, open_bus
from aura.common.config import BusConfig
from aura.common.logs import Throttled
from aura.common.outbox import DiskOutbox
from aura.common.schemas import Anomaly, Control, PayloadError, Telemetry, decode
from aura.common.service import run_loop
from aura.services.detector.detector import Detector
from aura.services.detector.residuals import Pairer

log = logging.getLogger("aura.detector")
SERVICE = "detector"
STATUS_EVERY = 60.0  # s of wall time between status lines


class Handler:
    """One bus message in; events out through `publish`."""

    def __init__(self, detector: Detector, publish: Callable[[Anomaly], None]) -> None:
        s = detector.settings
        self.detector = detector
        self.publish = publish
        self.pairer = Pairer(s.pair_tolerance_s)
        self.partner_timeout_s = s.partner_timeout_s
        self._heard = {"real": time.monotonic(), "twin": time.monotonic()}  # wall time of each stream's last sample
        self.stats: Counter[str] = Counter()
        self._warn = Throttled(log)
        self._next_status = time.monotonic() + STATUS_EVERY
        self._hold_md2 = 0.0  # the hold test's statistic summed, for the status line
        self._hold_samples = 0

    def __call__(self, message: Message) -> None:
        if message.tag == "control":
            self._control(message)
            return
        try:
            sample = decode(message.payload, Telemetry)
        except PayloadError as exc:
            self.stats["bad:payload"] += 1
            self._warn.warning("payload", "ignored a payload on %s: %s", message.key, exc)
            return
        if sample.source != message.tag:
            self.stats["bad:source"] += 1
            self._warn.warning("source", "ignored a %s sample on %s", sample.source, message.key)
            return
        if sample.t < self.pairer.latest(sample.source) - 5.0:
            log.warning("vehicle time went back to %.2f s: pairing afresh", sample.t)
            self.pairer.reset()
        self._heard[sample.source] = time.monotonic()
        result = self.pairer.feed(sample)
        self._unpaired(result.unpaired_real, result.unpaired_twin)
        for real, twin in result.pairs:
            self.stats["pairs"] += 1
            step = self.detector.step(real, twin)
            if step.hold_md2 is not None:
                self._hold_md2 += step.hold_md2
                self._hold_samples += 1
            if step.gated:
                self.stats[f"gated:{step.gated}"] += 1
            if step.anomaly is not None:
                self.stats["events"] += 1
                a = step.anomaly
                self.publish(a)  # logged after: a line in the log means the anomaly is on disk and on the bus
                log.warning("anomaly %s (%s test): MD² %.1f > %.1f (%d dof) from t=%.2f s, detected t=%.2f s; top: %s",
                            a.id, a.test, a.md2, a.threshold, a.dof, a.onset_t, a.detected_t, _top(a))
            if step.ended:
                log.info("event %s is over: re-armed at t=%.2f s", step.ended, step.t)

    def _unpaired(self, real: list[Telemetry], twin: list[Telemetry]) -> None:
        for sample in real:
            self.stats["unpaired:real"] += 1
            self.detector.no_partner(sample)
            self._warn.warning("no_twin", "real sample t=%.2f s had no twin partner: not evaluated (is the twin "
                               "running?)", sample.t)
        for sample in twin:
            self.stats["unpaired:twin"] += 1
            self._warn.warning("no_real", "twin sample t=%.2f s had no real partner: dropped", sample.t)

    def tick(self, now: float) -> None:
        """On the wall clock: let go of samples whose partner stream went silent, and the status line."""
        if now - self._heard["twin"] > self.partner_timeout_s:
            self._unpaired(self.pairer.give_up("real"), [])
        if now - self._heard["real"] > self.partner_timeout_s:
            self._unpaired([], self.pairer.give_up("twin"))
        self.status(now)

    def _control(self, message: Message) -> None:
        try:
            control = decode(message.payload, Control)
        except PayloadError as exc:
            self.stats["bad:control"] += 1
            self._warn.warning("control", "ignored a control payload on %s: %s", message.key, exc)
            return
        try:
            log.info("%s", self.detector.control(control))
        except KeyError as exc:
            self.stats["bad:control_id"] += 1
            log.warning("%s", exc.args[0] if exc.args else exc)

    def status(self, now: float) -> None:
        if now < self._next_status:
            return
        self._next_status = now + STATUS_EVERY
        stats = ", ".join(f"{k} {v}" for k, v in sorted(self.stats.items()))
        log.info("detector: %s; nominal marking %s, %d adapted updates", stats or "no samples yet",
                 "on" if self.detector.nominal else "off", self.detector.updates)
        if self._hold_samples:
            # about 2 when [detector] hold_sigma fits the vehicle's velocity source (deploy/README.md)
            log.info("hold test: mean MD² %.2f over %d samples with the sticks held",
                     self._hold_md2 / self._hold_samples, self._hold_samples)


def _top(anomaly: Anomaly, n: int = 3) -> str:
    top = sorted(anomaly.contributions.items(), key=lambda kv: -kv[1])[:n]
    return ", ".join(f"{c} {share:.0%}" for c, share in top) or "-"


def serve(bus_config: BusConfig, detector: Detector, stop: threading.Event) -> None:
    """Run the detector until `stop` is set; its adapted state is saved on the way out."""
    inbox = Inbox()
    state_file = detector.settings.state_file
    # beside the state: an anomaly outlives a detector killed before anyone heard it (aura.common.outbox)
    outbox = DiskOutbox(f"{state_file}.outbox", keep=bus_config.history) if state_file else None
    with open_bus(bus_config, SERVICE) as bus:

        def publish(anomaly: Anomaly) -> None:
            anomaly.seq = bus.next_seq()
            if outbox is not None:
                outbox.add(anomaly)  # on disk before it is on the bus
            bus.put(bus.keys.anomaly, anomaly)

        handler = Handler(detector, publish)
        bus.subscribe(bus.keys.telemetry_real, inbox, tag="real")
        bus.subscribe(bus.keys.telemetry_twin, inbox, tag="twin")
        bus.subscribe(bus.keys.detector_control, inbox, tag="control")
        if outbox is not None and (recent := outbox.recent(Anomaly)):
            for anomaly in recent:  # into the fresh cache, for the subscribers that come back
                bus.put(bus.keys.anomaly, anomaly)
            log.info("put again the %d anomalies of the last %.0f s from %s", len(recent), outbox.replay_s,
                     outbox.directory)
        m = detector.model
        log.info("detector on %s + %s → %s: %d channels, frame %s, twin %s, re-anchoring %s, p_fa %g, %d of %d",
                 bus.keys.telemetry_real, bus.keys.telemetry_twin, bus.keys.anomaly, len(m.channels), m.frame,
                 m.twin_mode, m.reanchor, detector.settings.false_alarm_probability,
                 detector.settings.persistence_k, detector.settings.persistence_n)
        try:
            run_loop(inbox, handler, stop, log, tick=handler.tick, tick_interval=0.25)
        finally:
            if detector.settings.state_file:
                detector.save_state(detector.settings.state_file)
            if inbox.dropped:
                log.warning("dropped %d samples the detector could not keep up with", inbox.dropped)
