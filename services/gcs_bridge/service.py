"""The bridge on the bus: anomalies, characterisations and diagnoses in; STATUSTEXT and a HEARTBEAT out.

It joins the pilot's MAVLink network as a component of the vehicle's system (its own component id, a HEARTBEAT
of an onboard controller at ``heartbeat_hz``), so that QGroundControl and Cockpit show AURA's words as they show
the autopilot's. It sends nothing else: no command, nothing that moves the vehicle.
"""

import contextlib
import logging
import os
import threading
import time
from collections.abc import Iterator, Sequence
from typing import Any

from aura.common.bus import Inbox, Message, open_bus
from aura.common.config import BusConfig
from aura.common.logs import Throttled
from aura.common.schemas import Anomaly, Characterisation, Diagnosis, PayloadError, decode
from aura.services.gcs_bridge.config import GcsBridgeSettings
from aura.services.gcs_bridge.statustext import Chunk, Notice, Notices, Outbox

SERVICE = "gcs_bridge"
log = logging.getLogger("aura.gcs_bridge")


class LinkError(RuntimeError):
    """A MAVLink endpoint cannot be opened; the message says which and why."""


@contextlib.contextmanager
def open_links(settings: GcsBridgeSettings) -> Iterator[list[Any]]:
    """One pymavlink connection per endpoint, speaking MAVLink 2 as the bridge's component."""
    os.environ["MAVLINK20"] = "1"  # pymavlink reads it on import
    from pymavlink import mavutil

    links: list[Any] = []
    try:
        for endpoint in settings.mavlink:
            try:
                links.append(mavutil.mavlink_connection(endpoint, dialect="ardupilotmega",
                                                        source_system=settings.system_id,
                                                        source_component=settings.component_id))
            except (OSError, ValueError) as exc:
                raise LinkError(f"cannot open MAVLink endpoint {endpoint!r}: {exc}") from None
        yield links
    finally:
        for link in links:
            with contextlib.suppress(OSError):
                link.close()


class Bridge:
    """Turns payloads into notices and lets the outbox's chunks out on every link; the loop owns the clock."""

    def __init__(self, links: Sequence[Any], settings: GcsBridgeSettings) -> None:
        from pymavlink.dialects.v20 import ardupilotmega as mavlink

        self.links = list(links)
        self.settings = settings
        self.notices = Notices(settings.prefix)
        self.outbox = Outbox(settings.rate, settings.burst, settings.backlog)
        self.problems = Throttled(log)
        self._mavlink = mavlink
        self._dropped_said = 0

    def handle(self, message: Message) -> None:
        notice: Notice | None = None
        try:
            if message.tag == "anomaly":
                notice = self.notices.anomaly(decode(message.payload, Anomaly))
            elif message.tag == "characterisation":
                notice = self.notices.characterisation(decode(message.payload, Characterisation))
            elif message.tag == "diagnosis":
                notice = self.notices.diagnosis(decode(message.payload, Diagnosis))
        except PayloadError as exc:
            self.problems.warning(f"payload:{message.tag}", "ignored a payload on %s: %s", message.key, exc)
            return
        if notice is not None:
            self.outbox.add(notice)
            log.info("to the ground station: %s", notice.text)

    def heartbeat(self) -> None:
        m = self._mavlink
        for link in self.links:
            self._send(link, "HEARTBEAT", link.mav.heartbeat_send, m.MAV_TYPE_ONBOARD_CONTROLLER,
                       m.MAV_AUTOPILOT_INVALID, 0, 0, m.MAV_STATE_ACTIVE)

    def flush(self, now: float) -> None:
        for chunk in self.outbox.take(now):
            self._statustext(chunk)
        if self.outbox.dropped > self._dropped_said:
            log.warning("the ground station's backlog was full: %d STATUSTEXT chunks dropped so far",
                        self.outbox.dropped)
            self._dropped_said = self.outbox.dropped

    def _statustext(self, chunk: Chunk) -> None:
        for link in self.links:
            self._send(link, "STATUSTEXT", link.mav.statustext_send, chunk.severity, chunk.text, chunk.id, chunk.seq)

    def _send(self, link: Any, what: str, send: Any, *args: Any) -> None:
        try:
            send(*args)
        except OSError as exc:  # nobody listening yet on a udpout, a TCP peer gone: the next one may get through
            self.problems.warning(f"send:{link.address}", "sending %s to %s failed: %s", what, link.address, exc)

    def read(self) -> None:
        """Whatever the ground station sends is read and dropped: a udpin endpoint learns its address from it."""
        for link in self.links:
            with contextlib.suppress(OSError):
                while link.recv_msg() is not None:
                    pass


def serve(settings: GcsBridgeSettings, bus_config: BusConfig, stop: threading.Event) -> None:
    """Run until ``stop`` is set (SIGINT or SIGTERM in the CLI)."""
    period = 1.0 / settings.heartbeat_hz
    with open_links(settings) as links, open_bus(bus_config, SERVICE) as bus:
        bridge = Bridge(links, settings)
        inbox = Inbox()
        bus.subscribe(bus.keys.anomaly, inbox, tag="anomaly")
        bus.subscribe(bus.keys.characterisation, inbox, tag="characterisation")
        bus.subscribe(bus.keys.diagnosis, inbox, tag="diagnosis")
        log.info("gcs_bridge up: STATUSTEXT as %d/%d to %s", settings.system_id, settings.component_id,
                 ", ".join(settings.mavlink))
        next_beat = time.monotonic()
        while not stop.is_set():
            now = time.monotonic()
            if now >= next_beat:
                bridge.heartbeat()
                next_beat = max(next_beat + period, now)  # after a stall: on time again, no burst of beats
            bridge.read()
            bridge.flush(now)
            wait = bridge.outbox.wait(now)
            timeout = min(next_beat - now, 0.1 if wait is None else wait, 0.1)
            message = inbox.get(timeout=max(0.0, timeout))
            while message is not None:  # all that waits, then one flush: a burst keeps its order
                bridge.handle(message)
                message = inbox.get(timeout=0.0)
            bridge.flush(time.monotonic())
