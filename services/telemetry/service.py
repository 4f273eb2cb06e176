"""`aura telemetry`: the vehicle's MAVLink link (or a .tlog) onto `<root>/telemetry/real`.

The main loop reads the pymavlink connection (a log is replayed at `--replay-speed` by a reader thread
through a queue), feeds the Assembler, publishes each sample the moment the vehicle's clock reaches
its tick, keeps the link (heartbeat, stream requests) and says when the vehicle
falls silent, on wall time. Everything else is in the pure Assembler.
"""

import contextlib
import logging
import math
import os
import queue
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from aura.common.bus import open_bus
from aura.common.config import BusConfig
from aura.common.logs import Throttled
from aura.common.schemas import Telemetry
from aura.services.telemetry.assembler import Assembler
from aura.services.telemetry.config import TelemetrySettings, is_log, parse_replay_speed
from aura.services.telemetry.joining import heartbeat, stream_requests

log = logging.getLogger("aura.telemetry")

_END = object()  # the log is over
REQUEST_RETRY = 10.0  # s: ask again for streams that have not come
MAX_GAP = 3600.0  # s: a log's stamps stepping further than this (or back) are a jump of its clock, not a pause
MAX_PAUSE = 1.0  # s: a paced replay waits at most this long at a time, so that it stops when asked


class LinkError(RuntimeError):
    """The MAVLink connection cannot be opened; the message says why."""


def open_link(settings: TelemetrySettings) -> Any:
    """The pymavlink connection for `--mavlink`, speaking MAVLink 2 (pymavlink reads this variable)."""
    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil

    conn_str = settings.mavlink
    try:
        if is_log(conn_str):
            if not Path(conn_str).is_file():
                raise LinkError(f"no such telemetry log: {conn_str}")
            mavutil.set_dialect("ardupilotmega")
            return mavutil.mavlogfile(conn_str, robust_parsing=True)
        return mavutil.mavlink_connection(conn_str, dialect="ardupilotmega", baud=settings.baud,
                                          source_system=settings.system_id, source_component=settings.component_id,
                                          robust_parsing=True, autoreconnect=True)  # fmt: skip
    except (OSError, ValueError) as exc:
        raise LinkError(f"cannot open MAVLink connection {conn_str!r}: {exc}") from None


class LogStamps:
    """A log's recording time, message by message, with its corrupt stamps left out.

    A .tlog stamps each packet with 8 bytes of wall time; in a damaged or random file they are anything (years
    ahead, before 1970). Only a message that parsed is trusted with its stamp, and a step back, or ahead by more
    than `MAX_GAP`, is a jump: the time goes on from the last good stamp, counted, so the replay paces and its
    span adds up as recorded."""

    def __init__(self) -> None:
        self.jumps = 0
        self.span = 0.0  # s of recording covered
        self.jumped = False
        self.good = 0  # messages that parsed
        self._last: float | None = None
        self._offset = 0.0

    def stamp(self, msg: Any) -> float:
        raw = float(getattr(msg, "_timestamp", 0.0) or 0.0)
        self.jumped = False
        if msg.get_type() == "BAD_DATA" or msg.get_type().startswith("UNKNOWN") or not math.isfinite(raw):
            return self._last if self._last is not None else 0.0
        self.good += 1
        t = raw + self._offset
        if self._last is not None and not 0.0 <= t - self._last <= MAX_GAP:
            self.jumps += 1
            self.jumped = True
            self._offset += self._last - t
            t = self._last
        if self._last is not None:
            self.span += t - self._last
        self._last = t
        return t


class Reader(threading.Thread):
    """MAVLink off the connection into a queue: (message, wall time) pairs, then `_END` after a log."""

    def __init__(self, conn: Any, out: "queue.Queue[Any]", stop: threading.Event, replay: bool,
                 speed: float | None) -> None:  # fmt: skip
        super().__init__(name="mavlink-reader", daemon=True)
        self.conn, self.out, self.stop, self.replay, self.speed = conn, out, stop, replay, speed
        self.count = 0
        self._warn = Throttled(log)
        self.stamps = LogStamps()

    def run(self) -> None:
        start: tuple[float, float] | None = None  # (first recorded time, monotonic then)
        while not self.stop.is_set():
            try:
                msg = self.conn.recv_match(blocking=not self.replay, timeout=0.25)
            except Exception as exc:  # noqa: BLE001 - a serial unplugged, a socket error, a log pymavlink chokes on
                if self.replay:
                    log.warning("cannot read further in the log (%r); replaying what was read", exc)
                    self._finish()
                    return
                self._warn.warning("read", "reading the MAVLink link failed (%s); retrying", exc)
                self.stop.wait(0.5)
                continue
            if msg is None:
                if self.replay:
                    self._finish()
                    return
                continue
            self.count += 1
            if self.replay:
                wall = self.stamps.stamp(msg)
                if self.speed is not None:
                    if start is None or self.stamps.jumped:
                        start = (wall, time.monotonic())  # a jump in the log's clock: paced afresh from here
                    while (ahead := start[1] + (wall - start[0]) / self.speed - time.monotonic()) > 0:
                        if self.stop.wait(min(ahead, MAX_PAUSE)):
                            return
            else:
                wall = time.monotonic()
            self._put((msg, wall))

    def _put(self, item: Any) -> None:
        while not self.stop.is_set():
            with contextlib.suppress(queue.Full):
                self.out.put(item, timeout=0.25)
                return

    def _finish(self) -> None:
        left = self.conn.mav.buf_len()
        if self.count == 0:
            log.warning("the log %s holds no MAVLink message", self.conn.filename)
        elif self.stamps.good == 0:
            log.warning("the log %s holds no readable MAVLink message: %d pieces of corrupt or unknown bytes",
                        self.conn.filename, self.count)
        elif left:
            log.warning("the log %s is truncated: it ends %d bytes into a message, which was dropped",
                        self.conn.filename, left)
        self._put(_END)


def serve(settings: TelemetrySettings, bus_config: BusConfig, stop: threading.Event) -> Assembler:
    """Run until `stop` is set (or a replayed log ends); the Assembler, for its counts."""
    replay = is_log(settings.mavlink)
    speed = parse_replay_speed(settings.replay_speed) if replay else 1.0
    conn = open_link(settings)
    asm = Assembler(settings, vehicle=bus_config.vehicle)
    inbox: queue.Queue[Any] = queue.Queue(maxsize=10_000)
    reader = Reader(conn, inbox, stop, replay, speed) if replay else None
    warn = Throttled(log)

    def next_item() -> Any:
        """The next (message, wall time), None when nothing came within 0.1 s, or `_END` after a log."""
        if reader is not None:  # a log: paced in the reader thread
            try:
                return inbox.get(timeout=0.1)
            except queue.Empty:
                return None
        try:  # a live link: read here, one wake-up per packet between the socket and the bus
            msg = conn.recv_match(blocking=True, timeout=0.1)
        except Exception as exc:  # noqa: BLE001 - a serial unplugged or a socket error: say so, keep trying
            warn.warning("read", "reading the MAVLink link failed (%s); retrying", exc)
            stop.wait(0.5)
            return None
        return None if msg is None else (msg, time.monotonic())

    with open_bus(bus_config, "telemetry") as bus:
        key = bus.keys.telemetry_real

        def publish(sample: Telemetry | None) -> None:
            if sample is not None:
                bus.put(key, sample)

        log.info("%s %s; waiting for a submarine's HEARTBEAT; samples on %s at %g Hz",
                 "replaying" if replay else "listening on", settings.mavlink, key, settings.rate)
        if reader is not None:
            reader.start()
        try:
            _loop(settings, asm, conn=conn, next_item=next_item, stop=stop, replay=replay, publish=publish)
        finally:
            stop.set()
            if reader is not None:
                reader.join(timeout=2.0)
            with contextlib.suppress(OSError):
                conn.close()
    c = asm.counts
    log.info("stopped: %d messages (%d corrupt, %d unknown, %d implausible, %d off the vehicle's clock, %d ignored), "
             "%d reboots, %d samples", c["messages"], c["bad_data"], c["unknown"], c["bad_frame"], c["off_clock"],
             c["ignored"], c["reboots"], c["samples"])
    return asm


def _loop(settings: TelemetrySettings, asm: Assembler, *, conn: Any, next_item: Callable[[], Any],
          stop: threading.Event, replay: bool, publish: Any) -> None:  # fmt: skip
    warn = Throttled(log)
    next_heartbeat = 0.0
    next_silent = math.inf
    next_wait_note = time.monotonic() + 10.0
    asked: tuple[int, int, int] | None = None  # (system, reboots, resumes) the streams were asked for
    resumes = 0
    asked_at = -math.inf
    replay_wall = 0.0
    next_chores = 0.0
    while not stop.is_set():
        item = next_item()
        if item is _END:
            log.info("the log is over")
            return
        if item is not None:
            msg, wall = item
            if replay:
                replay_wall = wall
                asm.update_link(wall)  # a gap in a log is a silence of the vehicle
            was_silent = asm.link == "silent"
            try:
                asm.feed(msg, wall)
                for sample in asm.samples():
                    publish(sample)
            except Exception as exc:  # noqa: BLE001 - one odd message must not take the link down
                warn.warning("feed", "could not use a %s message (%r); carrying on", msg.get_type(), exc)
            if was_silent and asm.link == "ok":
                resumes += 1
                next_silent = math.inf
        now = replay_wall if replay else time.monotonic()
        if item is not None and now < next_chores:
            continue  # the link's chores can wait a few milliseconds
        next_chores = now + 0.05
        if asm.update_link(now):
            next_silent = now
        if asm.link == "silent" and now >= next_silent:
            next_silent = now + 1.0
            silent_t = asm.silent_time()
            if silent_t is not None:
                publish(asm.sample(silent_t))
        if replay:
            continue
        if now >= next_heartbeat:
            next_heartbeat = now + 1.0
            _send(conn, heartbeat())
        if asm.system is None:
            if now >= next_wait_note:
                next_wait_note = now + 10.0
                log.info("still waiting for a submarine's HEARTBEAT on %s", settings.mavlink)
            continue
        state = (asm.system, asm.counts["reboots"], resumes)
        if settings.stream_request != "none" and (state != asked or (now - asked_at > REQUEST_RETRY
                                                                      and _missing(asm))):
            asked, asked_at = state, now
            for request in stream_requests(settings, asm.system, asm.component or 1):
                _send(conn, request)


def _missing(asm: Assembler) -> bool:
    """Some value the streams should bring has not come (or has gone stale)."""
    sample_t = asm.clock
    if sample_t is None:
        return True
    return not {"roll", "servo1", "depth"} <= set(asm.values_seen(sample_t))


def _send(conn: Any, msg: Any) -> None:
    try:
        conn.mav.send(msg)
    except OSError as exc:
        log.debug("could not send %s: %s", msg.get_type(), exc)
