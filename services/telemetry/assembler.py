"""MAVLink messages in, `aura.telemetry/1` samples out, on the vehicle's own clock.

`Assembler(settings)` takes every message of a link or a log with `feed(msg, wall_time)`: from any
component, in any order, at each message's own rate (real ArduSub sends SERVO_OUTPUT_RAW at 2 Hz and
ATTITUDE at 20). It follows one submarine (the first heard, or the configured system) and keeps the latest
value of each channel with the vehicle time it was seen. Vehicle time is the newest `time_boot_ms`; once
it has passed a publish tick (multiples of 1/rate), the sample of that tick is made, before the message
that passed it is taken in, and `samples()` hands it to the caller: every value seen up to `t` with its
age there; a value never seen, or older than `max_age`, is absent. So a sample holds all of the messages
an autopilot sends together at its tick's time, however the caller paces its reads (one period later, when
the next ones come). Pilot commands come from the ground station's MANUAL_CONTROL while it is fresh, else
from RC_CHANNELS (which reflects them on ArduSub). Link liveness is the one thing on wall time:
`update_link(wall_now)` says when the vehicle falls silent and `feed` when it is back.

Bad input (corrupt bytes and bad CRCs as pymavlink's BAD_DATA, unknown messages, non-finite values, a
vehicle that is not a submarine, an unknown mode) is counted and logged once per kind, never raised.
"""

import logging
import math
from collections import deque
from dataclasses import dataclass
from typing import Any, Literal

from aura.common.boot_clock import BootClock
from aura.common.channels import CHANNELS, PILOT_AXES, PILOT_CHANNELS, manual_control_to_rc
from aura.common.logs import Throttled
from aura.common.plausible import check_message
from aura.common.schemas import Reading, StatusText, Telemetry
from aura.common.vehicle.controller import MODE_NUMBERS
from aura.services.telemetry.config import TelemetrySettings

log = logging.getLogger("aura.telemetry")

MODE_NAMES = {number: name for name, number in MODE_NUMBERS.items()}
# ArduSub's FRAME_CONFIG values (AP_Motors6DOF sub_frame_t), as AURA names its frames where it has them.
FRAME_CONFIG = {0: "bluerov1", 1: "vectored", 2: "vectored_6dof", 3: "vectored_6dof_90", 4: "simplerov_3",
                5: "simplerov_4", 6: "simplerov_5", 7: "custom"}  # fmt: skip
MAV_TYPE_SUBMARINE = 12
MAV_TYPE_GCS = 6
MAV_AUTOPILOT_INVALID = 8  # cameras, companion computers, ground stations: not a vehicle
MAV_MODE_FLAG_SAFETY_ARMED = 128
UINT16_UNUSED = 65535
REBOOT_JUMP = 5.0  # s: time_boot_ms that far back means the autopilot restarted
TICK_GAP = 2.0  # s: a longer jump of vehicle time restarts the ticks instead of replaying each one
_MS = 1e-3  # s: time_boot_ms's resolution
_EXTRAPOLATE = 1.0  # s: at most this far past the newest time_boot_ms for messages without one
# MANUAL_CONTROL's field for each pilot axis (pitch and roll are its s and t extensions).
MANUAL_FIELDS = dict(zip(PILOT_AXES, ("s", "t", "z", "r", "x", "y"), strict=True))


@dataclass(slots=True)
class _Value:
    value: float
    seen: float  # vehicle time, s
    msg: str
    field: str
    unit: str


def _absent(channel: str, raw: float) -> bool:
    """The vehicle's way of saying 'no value': no pulse on a servo, an unused RC channel, unknown voltage or current."""
    if channel.startswith("servo"):
        return raw == 0
    if channel.startswith("pilot_"):
        return raw in (0, UINT16_UNUSED)
    if channel == "battery_voltage":
        return raw in (0, UINT16_UNUSED)
    if channel == "battery_current":
        return raw == -1  # no current sensor
    return False


def _frame_of(msg: Any) -> str | None:
    return FRAME_CONFIG.get(round(msg.param_value)) if msg.param_id == "FRAME_CONFIG" else None


def _frame_in(text: str) -> str | None:
    """ArduPilot announces its frame at boot: "Frame: VECTORED_6DOF"."""
    return text.removeprefix("Frame: ").strip().lower() or None if text.startswith("Frame: ") else None


# For each message: (channel, field, SI value = raw / factor).
_BY_MSG: dict[str, list[tuple[str, str, float]]] = {}
for _ch in CHANNELS.values():
    _BY_MSG.setdefault(_ch.mavlink_msg, []).append((_ch.name, _ch.field, _ch.to_mavlink))


class Assembler:
    """`feed(msg, wall_time)`, then `samples()` → the samples of the ticks the vehicle's clock has passed."""

    def __init__(self, settings: TelemetrySettings | None = None, vehicle: str = "rov1") -> None:
        self.settings = settings or TelemetrySettings()
        self.vehicle = vehicle
        self.period = 1.0 / self.settings.rate
        self.system: int | None = self.settings.vehicle_system
        self.component: int | None = None
        self.mode: str | None = None
        self.mode_number: int | None = None
        self.armed: bool | None = None
        self.frame: str | None = None
        self.link: Literal["ok", "silent"] = "ok"
        self.counts: dict[str, int] = {"messages": 0, "bad_data": 0, "unknown": 0, "ignored": 0, "bad_frame": 0,
                                       "off_clock": 0, "samples": 0, "reboots": 0}  # fmt: skip
        self.last_wall: float | None = None  # wall time of the vehicle's newest message
        self.clock: float | None = None  # vehicle time, s: the newest time_boot_ms
        self._clock_wall = 0.0
        self._boot = BootClock(back=REBOOT_JUMP)  # which boot times may move the clock
        self._values: dict[str, _Value] = {}
        self._manual: tuple[tuple[float, ...], float] | None = None  # (rc 1-6 µs, vehicle time)
        self._gain = self.settings.pilot_gain
        self._statustext: deque[StatusText] = deque(maxlen=max(1, self.settings.statustext_max))
        self._chunks: dict[int, list[str]] = {}
        self._tick_k: int | None = None  # the next tick is _tick_k * period
        self._ready: list[Telemetry] = []
        self._last_t = -math.inf
        self._seq = 0
        self._warn = Throttled(log)
        self._not_subs: set[int] = set()
        self._early_frames: dict[int, str] = {}
        self._early_texts: dict[int, deque[Any]] = {}
        self._pending_texts: deque[Any] = deque(maxlen=20)

    # --- input ---------------------------------------------------------------------------------------

    def feed(self, msg: Any, wall_time: float) -> None:
        """One message from the link or a log; `wall_time` is when it arrived (or was recorded)."""
        self.counts["messages"] += 1
        kind: str = msg.get_type()
        if kind == "BAD_DATA":
            self.counts["bad_data"] += 1
            reason = str(getattr(msg, "reason", "corrupt bytes"))
            self._warn.warning("bad_data", "skipped corrupt MAVLink bytes (%s)", reason[:120])
            return
        if kind.startswith("UNKNOWN"):
            self.counts["unknown"] += 1
            self._warn.warning("unknown", "skipped a MAVLink message this dialect does not know (%s)", kind)
            return
        src = msg.get_srcSystem()
        if kind == "HEARTBEAT":
            self._heartbeat(msg, src, wall_time)
            return
        if kind == "MANUAL_CONTROL":
            self._manual_control(msg, src, wall_time)
            return
        if self.system is None or src != self.system:
            if kind in ("STATUSTEXT", "PARAM_VALUE") and self.system is None:
                self._early(msg, kind, src)
            self.counts["ignored"] += 1
            return
        channels = _BY_MSG.get(kind)
        from_autopilot = msg.get_srcComponent() == self.component
        if channels is not None and not from_autopilot:
            self.counts["ignored"] += 1  # another component of the vehicle (a camera, a companion): not its state
            return
        read: dict[str, float] = {}
        if channels is not None:
            read, bad = check_message(msg, channels, _absent)
            if bad is not None:
                self.counts["bad_frame"] += 1
                self._warn.warning("bad_frame", "rejected a %s frame the vehicle cannot send: %s", kind, bad)
                return
        self._alive(wall_time)
        # Only the autopilot's clock is vehicle time (a camera component counts from its own boot).
        boot_ms = getattr(msg, "time_boot_ms", None) if from_autopilot else None
        if boot_ms is not None:
            verdict = self._boot.observe(boot_ms / 1000.0, wall_time)
            if verdict == "held":
                self.counts["off_clock"] += 1
                self._warn.warning("off_clock", "ignored a %s with time_boot_ms %.3f s against the vehicle's clock "
                                   "%.3f s: stale, replayed or a clock jump not confirmed", kind, boot_ms / 1000.0,
                                   self._boot.newest or 0.0)
                return
            self._advance(boot_ms / 1000.0, wall_time)
        if kind == "PARAM_VALUE":
            self.frame = _frame_of(msg) or self.frame
            return
        if self.clock is None:
            if kind == "STATUSTEXT":
                self._pending_texts.append(msg)  # stamped when the clock starts
            return
        seen = self._now(wall_time) if boot_ms is None else boot_ms / 1000.0
        if channels is not None:
            for name, value in read.items():
                old = self._values.get(name)
                if old is not None and old.seen > seen:
                    continue  # an older frame that came late never overwrites a newer value
                ch = CHANNELS[name]
                self._values[name] = _Value(value, seen, kind, ch.field, ch.unit)
        elif kind == "STATUSTEXT":
            self._status(msg, seen)
        elif kind == "NAMED_VALUE_FLOAT" and msg.name == "PilotGain" and 0.0 < msg.value <= 1.0:
            self._gain = float(msg.value)

    def _early(self, msg: Any, kind: str, src: int) -> None:
        """Before the submarine's heartbeat: remember what names its frame (it says so once, at boot)."""
        frame = _frame_of(msg) if kind == "PARAM_VALUE" else _frame_in(str(msg.text))
        if frame:
            self._early_frames[src] = frame
        if kind == "STATUSTEXT" and msg.get_srcComponent() == 1:
            self._early_texts.setdefault(src, deque(maxlen=20)).append(msg)

    def _heartbeat(self, msg: Any, src: int, wall_time: float) -> None:
        if msg.type == MAV_TYPE_GCS or msg.autopilot == MAV_AUTOPILOT_INVALID:
            return  # a ground station, a camera, a companion computer
        if msg.type != MAV_TYPE_SUBMARINE:
            if src not in self._not_subs and (self.system is None or src == self.system):
                self._not_subs.add(src)
                log.warning("system %d is not a submarine (HEARTBEAT type %d, autopilot %d): AURA follows "
                            "ArduSub submarines only; ignoring it", src, msg.type, msg.autopilot)
            return
        if self.system is None:
            self.system = src
            self.frame = self._early_frames.get(src, self.frame)
            self._pending_texts.extend(self._early_texts.pop(src, ()))
            log.info("following the submarine on system %d (autopilot component %d)", src, msg.get_srcComponent())
        if src != self.system:
            if src not in self._not_subs:
                self._not_subs.add(src)
                log.warning("system %d is another submarine: AURA follows system %d only ([telemetry] "
                            "vehicle_system chooses); ignoring it", src, self.system)
            self.counts["ignored"] += 1
            return
        if self.component is None:
            self.component = msg.get_srcComponent()
        elif msg.get_srcComponent() != self.component:
            self.counts["ignored"] += 1
            self._warn.warning("component", "ignored a HEARTBEAT of component %d of system %d: its autopilot is "
                               "component %d", msg.get_srcComponent(), src, self.component)
            return
        self._boot.heartbeat()
        self._alive(wall_time)
        number = int(msg.custom_mode)
        name = MODE_NAMES.get(number)
        if name is None and number != self.mode_number:
            self._warn.warning("mode", "the vehicle reports mode number %d, unknown to ArduSub", number)
        self.mode, self.mode_number = name, number
        self.armed = bool(msg.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)

    def _manual_control(self, msg: Any, src: int, wall_time: float) -> None:
        # ArduSub obeys only its own ground station; so does AURA's reading of the pilot's commands.
        if src != self.settings.gcs_system_id or self.system is None or msg.target not in (0, self.system):
            self.counts["ignored"] += 1
            return
        if self.clock is None:
            return
        ext = msg.enabled_extensions
        rc = manual_control_to_rc(msg.x, msg.y, msg.z, msg.r, gain=self._gain,
                                  pitch=msg.s if ext & 1 else None, roll=msg.t if ext & 2 else None)
        self._manual = (rc, self._now(wall_time))

    def _status(self, msg: Any, seen: float) -> None:
        text = str(msg.text)
        chunk_id = getattr(msg, "id", 0)
        if chunk_id:
            # MAVLink 2 splits a long text into 50-character chunks sharing an id; a short one ends it.
            parts = self._chunks.setdefault(chunk_id, [])
            parts.append(text)
            if len(text) >= 50 and len(parts) < 8:
                return
            text = "".join(self._chunks.pop(chunk_id))
        severity = min(7, max(0, int(msg.severity)))
        self._statustext.append(StatusText(t=seen, severity=severity, text=text))
        log.log(logging.WARNING if severity <= 4 else logging.INFO, "vehicle says: %s", text)
        self.frame = _frame_in(text) or self.frame

    # --- time ----------------------------------------------------------------------------------------

    def _advance(self, boot_s: float, wall_time: float) -> None:
        if self.clock is not None and boot_s < self.clock - REBOOT_JUMP:
            self.counts["reboots"] += 1
            log.warning("the vehicle's clock went back from %.1f s to %.1f s: it restarted; starting afresh",
                        self.clock, boot_s)
            self._close_ticks(self.clock)  # the ticks up to the restart are complete
            self._values.clear()
            self._manual = None
            self._tick_k = None
            self._last_t = -math.inf
            self.clock = None
        if self.clock is None or boot_s > self.clock:
            first = self.clock is None
            if self.clock is not None:
                # after a jump, the ticks up to the old clock only: they start afresh from the new one
                jump = boot_s - self.clock > TICK_GAP
                self._close_ticks(self.clock if jump else boot_s - _MS / 2)
                if jump:
                    self._tick_k = None
            self.clock = boot_s
            self._clock_wall = wall_time
            if first:
                for text in self._pending_texts:
                    self._status(text, boot_s)
                self._pending_texts.clear()
        if self._tick_k is None:
            self._tick_k = math.ceil(boot_s * self.settings.rate - 1e-9)

    def _close_ticks(self, through: float) -> None:
        """The samples of the ticks up to `through`, made of what came before the message that moved the clock."""
        if self._tick_k is None:
            return
        while (tick := self._tick_k / self.settings.rate) <= through + 1e-9:
            sample = self.sample(tick) if tick > self._last_t else None
            if sample is not None:
                self._ready.append(sample)
            self._tick_k += 1

    def _now(self, wall_time: float) -> float:
        """The vehicle time of a message that carries none: the clock, moved on by the wall time since."""
        assert self.clock is not None
        return self.clock + min(_EXTRAPOLATE, max(0.0, wall_time - self._clock_wall))

    def samples(self) -> list[Telemetry]:
        """The samples of the ticks the clock has passed since the last call, oldest first."""
        ready, self._ready = self._ready, []
        return ready

    # --- liveness (wall time) --------------------------------------------------------------------------

    def _alive(self, wall_time: float) -> None:
        if self.link == "silent" and self.last_wall is not None:
            log.info("the vehicle is back after %.1f s of silence", wall_time - self.last_wall)
            self.link = "ok"
        self.last_wall = wall_time

    def update_link(self, wall_now: float) -> bool:
        """True when the vehicle has just fallen silent (nothing from it for `silent_after` seconds)."""
        if self.link == "ok" and self.last_wall is not None and wall_now - self.last_wall > self.settings.silent_after:
            self.link = "silent"
            log.warning("the vehicle fell silent: nothing from system %s for %.1f s", self.system,
                        wall_now - self.last_wall)
            return True
        return False

    def silent_time(self) -> float | None:
        """The vehicle time to stamp a sample that says the link is silent: the last the vehicle told.

        Not run on by wall time: the vehicle's clock is unknown while it is silent, and a guess ahead
        of it would swallow the ticks once it is back.
        """
        if self.clock is None:
            return None
        return max(self._last_t, self.clock)

    # --- output --------------------------------------------------------------------------------------

    @property
    def ready(self) -> bool:
        """A submarine was heard and its clock is running."""
        return self.system is not None and self.clock is not None

    def values_seen(self, t: float) -> list[str]:
        """The channels with a value no older than `max_age` at `t`."""
        return [name for name, v in self._values.items() if t - v.seen <= self.settings.max_age]

    def sample(self, t: float) -> Telemetry | None:
        """The sample at vehicle time `t`, or None before a submarine and its clock were heard."""
        if not self.ready:
            return None
        max_age = self.settings.max_age
        values: dict[str, Reading] = {}
        for name, v in self._values.items():
            age = t - v.seen
            if age <= max_age:
                values[name] = Reading(value=v.value, msg=v.msg, field=v.field, unit=v.unit, age=max(0.0, age))
        if self._manual is not None and t - self._manual[1] <= self.settings.manual_control_timeout:
            rc, seen = self._manual
            age = max(0.0, t - seen)
            for name, axis, value in zip(PILOT_CHANNELS, PILOT_AXES, rc, strict=True):
                values[name] = Reading(value=value, msg="MANUAL_CONTROL", field=MANUAL_FIELDS[axis], unit="us",
                                       age=age)
        window = t - self.settings.statustext_window
        texts = [s for s in self._statustext if window <= s.t <= t + _EXTRAPOLATE]
        texts = texts[len(texts) - self.settings.statustext_max:] if self.settings.statustext_max else []
        self._seq += 1
        self.counts["samples"] += 1
        self._last_t = max(self._last_t, t)
        return Telemetry(
            vehicle=self.vehicle, t=max(0.0, t), seq=self._seq, source="real", mode=self.mode,
            mode_number=self.mode_number, armed=self.armed, frame=self.frame, link=self.link, values=values,
            statustext=texts,
        )  # fmt: skip
