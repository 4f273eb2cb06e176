"""`aura sim`'s loop: a VehicleLink on a real pymavlink connection, paced at `--speed` or flat out.

It is a MAVLink endpoint, not a Zenoh service: whatever listens on the link (`aura telemetry`,
QGroundControl, MAVProxy) sees an ArduSub submarine.
"""

import logging
import os
import secrets
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from aura.common.logs import Throttled
from aura.common.vehicle import load_params
from aura.sim.config import DEFAULT_PARAMS, SimSettings, parse_speed
from aura.sim.faults import parse_fault
from aura.sim.simulation import Simulation
from aura.sim.vehicle_link import VehicleLink

log = logging.getLogger("aura.sim")


def open_mavlink(conn: str, system_id: int, component_id: int) -> Any:
    """A pymavlink connection speaking MAVLink 2 (pymavlink picks its wire version from this variable)."""
    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil

    return mavutil.mavlink_connection(conn, dialect="ardupilotmega", source_system=system_id,
                                      source_component=component_id, robust_parsing=True)


class TlogWriter:
    """A ground station's .tlog: each packet after its 8-byte big-endian µs stamp, here on vehicle time."""

    def __init__(self, path: Path, epoch: float | None = None) -> None:
        self._out = path.open("wb")
        self._epoch = time.time() if epoch is None else epoch

    def write(self, vehicle_t: float, packet: bytes) -> None:
        stamp = int((self._epoch + vehicle_t) * 1e6) & ~3  # the low bits name the link, as MAVProxy's do
        self._out.write(stamp.to_bytes(8, "big") + bytes(packet))

    def close(self) -> None:
        self._out.close()


def record(link: VehicleLink, path: Path, seconds: float, epoch: float | None = None) -> None:
    """Fly the link's vehicle for `seconds` at full speed, writing all it sends as a ground station's .tlog."""
    recorder = TlogWriter(path, epoch)
    try:
        for _ in range(round(seconds / link.sim.dt)):
            t = link.sim.t
            for msg in link.step():
                recorder.write(t, link.encode(msg))
    finally:
        recorder.close()


@dataclass
class Built:
    link: VehicleLink
    seed: int
    params_name: str


def build(settings: SimSettings) -> Built:
    """The simulated vehicle the settings describe; ValueError names what is wrong with them."""
    name = settings.params or DEFAULT_PARAMS[settings.frame or "vectored"]
    params = load_params(name)
    if settings.frame is not None and params.frame != settings.frame:
        raise ValueError(f"parameter set {name!r} is a {params.frame} vehicle, not --frame {settings.frame}")
    seed = settings.seed if settings.seed is not None else secrets.randbelow(2**31)
    vehicle_rng, sim_seed = np.random.SeedSequence(seed).spawn(2)
    if not settings.nominal_vehicle:
        params = params.randomised(np.random.default_rng(vehicle_rng))
    faults = [parse_fault(spec, settings.fault_at, params.n_thrusters) for spec in settings.faults]
    pilot = None if settings.profile == "none" else settings.profile
    # A vehicle flown from a ground station boots disarmed, as ArduSub does; a scripted pilot is under way.
    sim = Simulation(params, pilot=pilot, faults=faults, seed=int(sim_seed.generate_state(1)[0]),
                     initial_depth=settings.initial_depth, armed=pilot is not None)
    return Built(VehicleLink(sim, settings.system_id, settings.component_id), seed, name)


@dataclass
class RunStats:
    vehicle_time: float = 0.0
    wall_time: float = 0.0
    sent: int = 0
    received: int = 0
    bad: int = 0

    @property
    def real_time_factor(self) -> float:
        return self.vehicle_time / self.wall_time if self.wall_time > 0 else 0.0


def serve(settings: SimSettings, stop: threading.Event, built: Built | None = None) -> RunStats:
    """Fly until `stop` is set or `--duration` is flown; the loop's figures."""
    speed = parse_speed(settings.speed)
    built = built or build(settings)
    link = built.link
    sim = link.sim
    log.info("simulated %s (%s%s), seed %d, pilot %s, faults: %s; MAVLink on %s at speed %s",
             sim.params.frame, built.params_name, "" if settings.nominal_vehicle else ", randomised", built.seed,
             settings.profile, ", ".join(str(f) for f in sim.faults.faults) or "none", settings.mavlink,
             settings.speed)  # fmt: skip
    conn = open_mavlink(settings.mavlink, settings.system_id, settings.component_id)
    recorder = TlogWriter(Path(settings.tlog)) if settings.tlog else None
    warn = Throttled(log)
    stats = RunStats()
    active: tuple[str, ...] = ()
    next_status = settings.status_every
    wall0 = time.monotonic()
    try:
        while not stop.is_set() and (settings.duration is None or sim.t < settings.duration - 1e-9):
            while (incoming := conn.recv_msg()) is not None:
                stats.received += 1
                if incoming.get_type() == "BAD_DATA":
                    stats.bad += 1
                    warn.warning("bad", "ignored corrupt MAVLink bytes from the ground station")
                else:
                    link.handle(incoming)
                    if recorder is not None:
                        recorder.write(sim.t, incoming.get_msgbuf())  # the vehicle's time as it arrives
            for msg in link.step():
                buf = link.encode(msg)
                conn.write(buf)
                stats.sent += 1
                if recorder is not None and link.last is not None:
                    recorder.write(link.last.t, buf)
            sample = link.last
            if sample is not None:
                if sample.faults != active:
                    active = sample.faults
                    log.info("t=%.1f s: active faults now %s", sample.t, ", ".join(active) or "none")
                if sample.t >= next_status:
                    next_status += settings.status_every
                    log.info("t=%.0f s: %s %s, depth %.2f m, heading %.0f deg", sample.t, sample.mode,
                             "armed" if sample.armed else "disarmed", sample.true.depth,
                             np.degrees(sample.measured.heading))
            if speed is not None:
                ahead = wall0 + sim.t / speed - time.monotonic()
                if ahead > 0:
                    stop.wait(ahead)
    finally:
        stats.vehicle_time = sim.t
        stats.wall_time = time.monotonic() - wall0
        conn.close()
        if recorder is not None:
            recorder.close()
            log.info("recorded the link in %s", settings.tlog)
    log.info("flew %.1f s of vehicle time in %.1f s (%.0fx), sent %d messages", stats.vehicle_time,
             stats.wall_time, stats.real_time_factor, stats.sent)
    return stats
