"""A simulated vehicle behind an ArduSub-like MAVLink 2 endpoint: messages in, messages out, no sockets.

`VehicleLink(sim)` wraps a :class:`aura.common.vehicle.Simulation`. Each `step()` advances the vehicle
one control period and returns the MAVLink messages due in it (already packed with this vehicle's
system and component id, so `encode()` is free). `handle(msg)` takes what a ground station sends.
What it mimics of ArduSub (../shared/anchors/ardusub.md) is data: `sim/data/ardusub.toml`.

Who flies: the Simulation's scripted pilot, if it has one, until the ground station takes over: a
MANUAL_CONTROL from the GCS system replaces the script's sticks, a mode command replaces its modes.
With no script and no ground station the link leaves the Simulation's own `command()` inputs alone.
Failsafes run on vehicle time, as ArduSub's do: once the GCS flies, 3 s without MANUAL_CONTROL is
"Lost manual control" (neutral sticks, disarm); once a GCS heartbeat was seen, 5 s without one disarms.
"""

import math
import tomllib
from importlib.resources import files
from typing import Any, Literal

import msgspec
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from aura.common.channels import manual_control_to_rc
from aura.common.vehicle import MODE_NUMBERS, MODES, NEUTRAL_RC
from aura.sim.simulation import Sample, Simulation

MODE_NAMES = {number: name for name, number in MODE_NUMBERS.items()}
MSG_IDS: dict[str, int] = {cls.msgname: msg_id for msg_id, cls in mavlink.mavlink_map.items()}
UINT16_UNUSED = 65535
SEVERITY = {"emergency": 0, "alert": 1, "critical": 2, "error": 3, "warning": 4, "notice": 5, "info": 6,
            "debug": 7}  # fmt: skip
_STATUSTEXT_LEN = 50
_ATMOSPHERE_PA = 101325.0
_WATER_RHO_G = 997.0 * 9.80665  # ArduSub's fresh-water default (BARO_SPEC_GRAV 1.0)


class Stream(msgspec.Struct, forbid_unknown_fields=True):
    id: int
    name: str
    rate: float
    messages: list[str]


class Identity(msgspec.Struct, forbid_unknown_fields=True):
    firmware: str
    version: tuple[int, int, int] = (4, 7, 0)
    gcs_system_id: int = 255
    heartbeat_rate: float = 1.0


class Joystick(msgspec.Struct, forbid_unknown_fields=True):
    gain: float = 0.5


class Failsafe(msgspec.Struct, forbid_unknown_fields=True):
    gcs_timeout: float = 5.0
    gcs_action: Literal["warn", "disarm"] = "disarm"
    pilot_timeout: float = 3.0
    pilot_action: Literal["warn", "disarm"] = "disarm"


class FaultText(msgspec.Struct, forbid_unknown_fields=True):
    severity: Literal["emergency", "alert", "critical", "error", "warning", "notice", "info", "debug"]
    text: str


class Autopilot(msgspec.Struct, forbid_unknown_fields=True):
    """How the simulated autopilot behaves on its link (the file `sim/data/ardusub.toml`)."""

    identity: Identity
    joystick: Joystick
    failsafe: Failsafe
    stream: list[Stream]
    params: dict[str, float]
    frame_config: dict[str, int]
    fault_texts: dict[str, FaultText] = {}


def load_autopilot() -> Autopilot:
    text = files("aura.sim").joinpath("data/ardusub.toml").read_text(encoding="utf-8")
    return msgspec.convert(tomllib.loads(text), Autopilot)


def _int(x: float, lo: int, hi: int) -> int:
    """A field value for an integer MAVLink field; a non-finite value becomes the low bound."""
    if not math.isfinite(x):
        return lo
    return min(hi, max(lo, round(x)))


class VehicleLink:
    """`step()` → the messages of one control period; `handle(msg)` for what the ground station sends."""

    def __init__(
        self,
        sim: Simulation,
        system_id: int = 1,
        component_id: int = 1,
        *,
        autopilot: Autopilot | None = None,
    ) -> None:
        self.sim = sim
        self.system_id = system_id
        self.component_id = component_id
        self.autopilot = autopilot or load_autopilot()
        self.frame = sim.params.frame
        # The link decides who flies: the script (taken from the Simulation) or the ground station.
        self._script = sim.pilot
        sim.pilot = None
        self._mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self._streams = {s.id: s for s in self.autopilot.stream}
        # The heartbeat first: a ground station learns who speaks before what it says.
        self._default_interval: dict[int, float] = {
            mavlink.MAVLINK_MSG_ID_HEARTBEAT: 1.0 / self.autopilot.identity.heartbeat_rate}
        for stream in self.autopilot.stream:
            for name in stream.messages:
                self._default_interval[MSG_IDS[name]] = 1.0 / stream.rate
        self.intervals: dict[int, float | None] = dict(self._default_interval)  # None: not sent
        self._outbox: list[Any] = []
        self._requested: list[int] = []  # MAV_CMD_REQUEST_MESSAGE: once, in the next step
        self._gcs_mode: str | None = None
        self._gcs_rc: tuple[float, ...] | None = None
        self._last_manual: float | None = None
        self._last_gcs_heartbeat: float | None = None
        self.failsafe_pilot = False
        self.failsafe_gcs = False
        self.ignored = 0  # messages not for this vehicle or not from its ground station
        self.last: Sample | None = None
        self._booted = False
        self._faults_seen: tuple[str, ...] = ()

    # --- the ground station's side -------------------------------------------------------------------

    def handle(self, msg: Any) -> None:
        """One message from the link (ground station, companion computer, anything)."""
        kind = msg.get_type()
        target = getattr(msg, "target_system", getattr(msg, "target", 0))
        component = getattr(msg, "target_component", 0)
        if target not in (0, self.system_id) or component not in (0, self.component_id):
            self.ignored += 1  # for another vehicle, or another component of this one (a camera, say)
            return
        handler = _HANDLERS.get(kind)
        if handler is not None:
            handler(self, msg)

    def _on_heartbeat(self, msg: Any) -> None:
        if msg.type == mavlink.MAV_TYPE_GCS and msg.get_srcSystem() == self.autopilot.identity.gcs_system_id:
            self._last_gcs_heartbeat = self.sim.t
            if self.failsafe_gcs:
                self.failsafe_gcs = False
                self.statustext("info", "GCS Failsafe Cleared")

    def _on_manual_control(self, msg: Any) -> None:
        if msg.get_srcSystem() != self.autopilot.identity.gcs_system_id:
            self.ignored += 1  # ArduSub takes the sticks only from its own ground station
            return
        ext = getattr(msg, "enabled_extensions", 0)
        self._gcs_rc = manual_control_to_rc(
            msg.x, msg.y, msg.z, msg.r, gain=self.autopilot.joystick.gain,
            pitch=msg.s if ext & 1 else None, roll=msg.t if ext & 2 else None,
        )  # fmt: skip
        self._last_manual = self.sim.t
        if self.failsafe_pilot:
            self.failsafe_pilot = False
            self.statustext("info", "Manual control regained")

    def _on_command_long(self, msg: Any) -> None:
        cmd = msg.command
        result = mavlink.MAV_RESULT_ACCEPTED
        if cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            self._arm(msg.param1 >= 0.5)
        elif cmd == mavlink.MAV_CMD_DO_SET_MODE:
            result = self._set_mode(round(msg.param2))
        elif cmd == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = self._set_interval(round(msg.param1), msg.param2)
        elif cmd == mavlink.MAV_CMD_GET_MESSAGE_INTERVAL:
            msg_id = round(msg.param1)
            interval = self.intervals.get(msg_id)
            self._queue(mavlink.MAVLink_message_interval_message(msg_id, -1 if interval is None else
                                                                 round(interval * 1e6)))
        elif cmd == mavlink.MAV_CMD_REQUEST_MESSAGE and round(msg.param1) == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            self._queue(self._autopilot_version())
        elif cmd == mavlink.MAV_CMD_REQUEST_MESSAGE:
            msg_id = round(msg.param1)
            if msg_id in self._default_interval:
                self._requested.append(msg_id)
            else:
                result = mavlink.MAV_RESULT_UNSUPPORTED
        elif cmd == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._queue(self._autopilot_version())
        else:
            result = mavlink.MAV_RESULT_UNSUPPORTED
        self._ack(cmd, result, msg)

    def _on_set_mode(self, msg: Any) -> None:
        self._ack(mavlink.MAV_CMD_DO_SET_MODE, self._set_mode(msg.custom_mode), msg)

    def _on_request_data_stream(self, msg: Any) -> None:
        streams = self._streams.values() if msg.req_stream_id == 0 else (
            [self._streams[msg.req_stream_id]] if msg.req_stream_id in self._streams else [])
        rate = msg.req_message_rate if msg.start_stop else 0
        for stream in streams:
            for name in stream.messages:
                self.intervals[MSG_IDS[name]] = 1.0 / rate if rate > 0 else None

    def _on_param_request_read(self, msg: Any) -> None:
        names = list(self._params())
        name = msg.param_id if msg.param_index < 0 else (
            names[msg.param_index] if msg.param_index < len(names) else "")
        if name in names:
            self._queue(self._param_value(name))

    def _on_param_request_list(self, _msg: Any) -> None:
        for name in self._params():
            self._queue(self._param_value(name))

    def _arm(self, armed: bool) -> None:
        if armed and not self.sim.armed and self._last_manual is not None:
            self._last_manual = self.sim.t  # a fresh arming gets a fresh pilot timeout
        self.sim.command(armed=armed)

    def _set_mode(self, number: int) -> int:
        name = MODE_NAMES.get(number)
        if name not in MODES:  # this vehicle model flies MANUAL, STABILIZE and ALT_HOLD
            self.statustext("warning", "Flight mode change failed")
            return int(mavlink.MAV_RESULT_FAILED)
        self._gcs_mode = name
        self.sim.command(mode=name)
        return int(mavlink.MAV_RESULT_ACCEPTED)

    def _set_interval(self, msg_id: int, interval_us: float) -> int:
        if msg_id not in self._default_interval:
            return int(mavlink.MAV_RESULT_UNSUPPORTED)
        if interval_us < 0:
            self.intervals[msg_id] = None
        elif interval_us == 0:
            self.intervals[msg_id] = self._default_interval[msg_id]
        else:
            self.intervals[msg_id] = interval_us * 1e-6
        return int(mavlink.MAV_RESULT_ACCEPTED)

    def _ack(self, command: int, result: int, msg: Any) -> None:
        self._queue(mavlink.MAVLink_command_ack_message(command, result, 0, 0, msg.get_srcSystem(),
                                                        msg.get_srcComponent()))

    def _autopilot_version(self) -> Any:
        """Who this autopilot is, for a ground station such as QGroundControl that asks."""
        major, minor, patch = self.autopilot.identity.version
        version = (major << 24) | (minor << 16) | (patch << 8) | mavlink.FIRMWARE_VERSION_TYPE_DEV
        capabilities = (mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                        | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT)
        return mavlink.MAVLink_autopilot_version_message(capabilities, version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8,
                                                         0, 0, 0)

    def _params(self) -> dict[str, float]:
        params = dict(self.autopilot.params)
        params["FRAME_CONFIG"] = float(self.autopilot.frame_config.get(self.frame, 0))
        return params

    def _param_value(self, name: str) -> Any:
        params = self._params()
        index = list(params).index(name)
        return mavlink.MAVLink_param_value_message(name.encode(), params[name], mavlink.MAV_PARAM_TYPE_REAL32,
                                                   len(params), index)

    # --- the vehicle's side --------------------------------------------------------------------------

    def statustext(self, severity: str, text: str) -> None:
        """Queue a STATUSTEXT for the next step (ArduSub's own warnings; cut to 50 characters)."""
        self._queue(mavlink.MAVLink_statustext_message(SEVERITY[severity], text[:_STATUSTEXT_LEN].encode()))

    def _queue(self, msg: Any) -> None:
        self._outbox.append(msg)

    def step(self) -> list[Any]:
        """Advance one control period; the messages due in it, packed (see `encode`)."""
        self._fly(self.sim.t)
        sample = self.sim.step()
        self.last = sample
        out = self._outbox
        self._outbox = []
        if not self._booted:
            # ArduPilot announces itself and its frame as it boots.
            self._booted = True
            out[:0] = [mavlink.MAVLink_statustext_message(SEVERITY["info"], text.encode()) for text in
                       (self.autopilot.identity.firmware, f"Frame: {self.frame.upper()}")]
        out.extend(self._due(sample))
        if sample.faults != self._faults_seen:
            for fault in sample.faults:
                said = self.autopilot.fault_texts.get(fault.partition(":")[0])
                if fault not in self._faults_seen and said is not None:
                    out.append(mavlink.MAVLink_statustext_message(SEVERITY[said.severity], said.text.encode()))
            self._faults_seen = sample.faults
        for msg in out:
            msg.pack(self._mav)
            self._mav.seq = (self._mav.seq + 1) % 256
        return out

    def encode(self, msg: Any) -> bytes:
        """The MAVLink 2 bytes of a message: as packed by `step()`, or packed now with this link's ids."""
        buf = msg.get_msgbuf()
        if buf is None or msg.get_srcSystem() != self.system_id:
            buf = msg.pack(self._mav)
            self._mav.seq = (self._mav.seq + 1) % 256
        return bytes(buf)

    def _fly(self, t: float) -> None:
        mode: str | None = None
        rc: tuple[float, ...] | None = None
        if self._script is not None:
            mode, rc = self._script(t)
        mode = self._gcs_mode or mode
        rc = self._gcs_rc if self._gcs_rc is not None else rc
        self.sim.command(mode=mode, rc=rc)
        fs = self.autopilot.failsafe
        if (self._last_manual is not None and not self.failsafe_pilot and self.sim.armed
                and t - self._last_manual > fs.pilot_timeout):
            self.failsafe_pilot = True
            self.statustext("critical", "Lost manual control")
            self._gcs_rc = NEUTRAL_RC
            self.sim.command(rc=NEUTRAL_RC, armed=False if fs.pilot_action == "disarm" else None)
        if (self._last_gcs_heartbeat is not None and not self.failsafe_gcs
                and t - self._last_gcs_heartbeat > fs.gcs_timeout):
            self.failsafe_gcs = True
            self.statustext("critical", "GCS Failsafe")
            if fs.gcs_action == "disarm":
                self.sim.command(armed=False)

    def _due(self, sample: Sample) -> list[Any]:
        t = sample.t
        out: list[Any] = []
        for msg_id, interval in self.intervals.items():
            on_grid = interval is not None and self._passes_multiple(t, interval)
            if not on_grid and msg_id not in self._requested:
                continue
            out.extend(self._build(msg_id, sample))
        self._requested.clear()
        return out

    def _passes_multiple(self, t: float, interval: float) -> bool:
        """Whether a multiple of `interval` falls in the control period up to `t`, (t - dt, t]: a stream is sent on
        that grid of vehicle time, so its phase, and what a ground station samples, never depends on when it was
        asked for."""
        return math.floor(t / interval + 1e-9) > math.floor((t - self.sim.dt) / interval + 1e-9)

    def _build(self, msg_id: int, s: Sample) -> list[Any]:
        m = s.measured
        ms = _int(s.t * 1000.0, 0, 2**32 - 1)
        if msg_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            return [self._heartbeat(s)]
        if msg_id == mavlink.MAVLINK_MSG_ID_ATTITUDE:
            return [mavlink.MAVLink_attitude_message(ms, m.roll, m.pitch, m.yaw, m.p, m.q, m.r)]
        if msg_id == mavlink.MAVLINK_MSG_ID_VFR_HUD:
            throttle = _int((s.rc[2] - 1100.0) / 8.0, 0, 100)
            return [mavlink.MAVLink_vfr_hud_message(0.0, math.hypot(m.vn, m.ve),
                                                    _int(math.degrees(m.heading), 0, 359) % 360,
                                                    throttle, -m.depth, m.climb)]
        if msg_id == mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            depth_mm = _int(m.depth * 1000.0, -(2**31), 2**31 - 1)
            return [mavlink.MAVLink_global_position_int_message(
                ms, 0, 0, -depth_mm, -depth_mm, _int(m.vn * 100.0, -32768, 32767),
                _int(m.ve * 100.0, -32768, 32767), _int(m.vd * 100.0, -32768, 32767),
                _int(math.degrees(m.heading) * 100.0, 0, 35999))]
        if msg_id == mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW:
            # Outputs with no motor send no pulse (0), as a disabled ArduSub servo output does.
            servo = [_int(x, 0, 65535) for x in s.servo[:8]] + [0] * (8 - min(8, len(s.servo)))
            return [mavlink.MAVLink_servo_output_raw_message(_int(s.t * 1e6, 0, 2**63) % 2**32, 0, *servo)]
        if msg_id == mavlink.MAVLINK_MSG_ID_RC_CHANNELS:
            # 1-6 the pilot; 7-11 camera pan, tilt, lights 1 and 2, video switch; the rest unused.
            chans = [_int(x, 0, 65535) for x in s.rc[:6]] + [1500, 1500, 1100, 1100, 1500]
            chans += [UINT16_UNUSED] * (18 - len(chans))
            return [mavlink.MAVLink_rc_channels_message(ms, 11, *chans, 255)]
        if msg_id == mavlink.MAVLINK_MSG_ID_SCALED_PRESSURE:
            return [mavlink.MAVLink_scaled_pressure_message(ms, 1005.0, 0.0, 3200)]  # inside the enclosure
        if msg_id == mavlink.MAVLINK_MSG_ID_SCALED_PRESSURE2:
            press = (_ATMOSPHERE_PA + _WATER_RHO_G * m.pressure_depth) / 100.0
            return [mavlink.MAVLink_scaled_pressure2_message(ms, press, 0.0, 1500)]
        if msg_id == mavlink.MAVLINK_MSG_ID_RAW_IMU:
            # the compass alone: AURA reads no raw accelerometer or gyro
            mag = [_int(b * 1e7, -32768, 32767) for b in m.field]
            return [mavlink.MAVLink_raw_imu_message(_int(s.t * 1e6, 0, 2**63), 0, 0, -1000, 0, 0, 0, *mag)]
        if msg_id == mavlink.MAVLINK_MSG_ID_SYS_STATUS:
            sensors = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                       | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
                       | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | mavlink.MAV_SYS_STATUS_SENSOR_BATTERY)
            remaining = _int((m.voltage - 13.2) / (16.8 - 13.2) * 100.0, 0, 100)
            return [mavlink.MAVLink_sys_status_message(
                sensors, sensors, sensors, 250, _int(m.voltage * 1000.0, 0, 65534),
                _int(m.current * 100.0, -1, 32767), remaining, 0, 0, 0, 0, 0, 0)]
        if msg_id == mavlink.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT:
            return [mavlink.MAVLink_named_value_float_message(ms, b"CamTilt", 0.0),
                    mavlink.MAVLink_named_value_float_message(ms, b"PilotGain", self.autopilot.joystick.gain),
                    mavlink.MAVLink_named_value_float_message(ms, b"Lights1", 0.0)]
        return []

    def _heartbeat(self, s: Sample) -> Any:
        # As real ArduSub reports it in every mode, MANUAL included (81 disarmed, 209 armed).
        base = (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
                | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED)
        if s.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        if self.failsafe_pilot or self.failsafe_gcs:
            state = mavlink.MAV_STATE_CRITICAL
        else:
            state = mavlink.MAV_STATE_ACTIVE if s.armed else mavlink.MAV_STATE_STANDBY
        return mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_SUBMARINE, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                                 base, MODE_NUMBERS.get(s.mode, 0), state, 3)


_HANDLERS = {
    "HEARTBEAT": VehicleLink._on_heartbeat,
    "MANUAL_CONTROL": VehicleLink._on_manual_control,
    "COMMAND_LONG": VehicleLink._on_command_long,
    "SET_MODE": VehicleLink._on_set_mode,
    "REQUEST_DATA_STREAM": VehicleLink._on_request_data_stream,
    "PARAM_REQUEST_READ": VehicleLink._on_param_request_read,
    "PARAM_REQUEST_LIST": VehicleLink._on_param_request_list,
}
