"""A minimal `.tlog` reader for `aura twin fit`: MAVLink messages to `aura.telemetry/1` samples.

Only what the fit needs: one sample per ATTITUDE message of the vehicle (its fastest stream), carrying
the latest value of every channel of `aura.common.channels` with its age, the mode and arming from the
vehicle's HEARTBEAT. Vehicle time is ATTITUDE.time_boot_ms; ages come from the log's own timestamps.
(The telemetry service has the full assembler; services do not import each other, and the fit runs
offline, so this reader stays this small.) Bad CRCs, other systems' messages, frames no vehicle can send
(`aura.common.plausible`), frames off the vehicle's boot clock (`aura.common.boot_clock`: stale, replayed, a jump
not confirmed) and a truncated tail are skipped and counted.
"""

from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from aura.common.boot_clock import BootClock
from aura.common.channels import CHANNELS
from aura.common.plausible import check_message
from aura.common.schemas import Reading, Telemetry
from aura.common.vehicle import MODE_NUMBERS

MAV_TYPE_SUBMARINE = 12
ARMED_FLAG = 128  # MAV_MODE_FLAG_SAFETY_ARMED
_MODE_NAMES = {number: name for name, number in MODE_NUMBERS.items()}
_BY_MESSAGE: dict[str, list[tuple[str, str, float]]] = {}
for _name, _ch in CHANNELS.items():
    _BY_MESSAGE.setdefault(_ch.mavlink_msg, []).append((_name, _ch.field, _ch.to_mavlink))


@dataclass
class Log:
    path: str
    samples: list[Telemetry]
    counts: Counter[str] = field(default_factory=Counter)


def _unused(name: str, raw: float) -> bool:
    return CHANNELS[name].mavlink_unit == "us" and (raw <= 0 or raw >= 65535)  # an unused output or channel


def read_tlog(path: str, vehicle: str = "rov1") -> Log:
    """Every ATTITUDE of the first submarine in the log, as a Telemetry sample."""
    from pymavlink import mavutil

    if not Path(path).is_file():
        raise FileNotFoundError(f"no such log file: {path}")
    log = Log(path, [])
    conn: Any = mavutil.mavlink_connection(path, dialect="ardupilotmega")
    source: tuple[int, int] | None = None
    latest: dict[str, tuple[float, float]] = {}  # channel → (SI value, log time it arrived)
    mode: str | None = None
    armed: bool | None = None
    frame: str | None = None
    clock = BootClock()
    try:
        while True:
            msg = conn.recv_match(blocking=False)
            if msg is None:
                break
            kind = msg.get_type()
            if kind == "BAD_DATA":
                log.counts["bad_data"] += 1
                continue
            src = (msg.get_srcSystem(), msg.get_srcComponent())
            if kind == "HEARTBEAT" and source is None and msg.type == MAV_TYPE_SUBMARINE:
                source = src
            if src != source:
                log.counts["other_systems"] += 1
                continue
            log.counts[kind] += 1
            now = float(getattr(msg, "_timestamp", 0.0))
            fields = _BY_MESSAGE.get(kind, [])
            read, bad = check_message(msg, fields, _unused) if fields else ({}, None)
            if bad is not None:
                log.counts["bad_frame"] += 1
                continue
            if kind == "ATTITUDE":
                verdict = clock.observe(msg.time_boot_ms / 1000.0, now)
                late = verdict == "current" and log.samples and msg.time_boot_ms / 1000.0 <= log.samples[-1].t
                if verdict == "held" or late:
                    log.counts["off_clock"] += 1
                    continue
                if verdict == "new_segment":
                    log.counts["segments"] += 1
            if kind == "HEARTBEAT":
                clock.heartbeat()
                mode = _MODE_NAMES.get(int(msg.custom_mode), f"MODE_{int(msg.custom_mode)}")
                armed = bool(msg.base_mode & ARMED_FLAG)
            elif kind == "STATUSTEXT":
                text = str(msg.text)
                if text.startswith("Frame: "):
                    frame = text.removeprefix("Frame: ").strip().lower() or None
            for name, value in read.items():
                latest[name] = (value, now)
            if kind == "ATTITUDE" and mode is not None:
                values = {}
                for name, (value, since) in latest.items():
                    ch = CHANNELS[name]
                    values[name] = Reading(value=value, msg=ch.mavlink_msg, field=ch.field, unit=ch.unit,
                                           age=max(0.0, now - since))
                log.samples.append(Telemetry(
                    vehicle=vehicle, t=msg.time_boot_ms / 1000.0, seq=len(log.samples) + 1, mode=mode,
                    mode_number=MODE_NUMBERS.get(mode), armed=armed,
                    frame=frame if frame in ("vectored", "vectored_6dof") else None, values=values))
    finally:
        conn.close()
    return log
