"""The telemetry channels: AURA's SI name for each value and where it lives in the vehicle's MAVLink terms.

Payloads carry SI values (m, m/s, rad, rad/s, s, V; depth positive down; PWM in µs). The signature of
an anomaly speaks the vehicle's own language instead, so each channel knows its MAVLink message, field,
unit and the factor from SI to that unit.
"""

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Channel:
    name: str
    unit: str  # SI unit of the payload value
    mavlink_msg: str
    field: str
    mavlink_unit: str
    to_mavlink: float  # mavlink value = to_mavlink * SI value
    angle: bool = False  # wraps at 2 pi (compare with a wrapped difference)

    def as_mavlink(self, value: float) -> float:
        if self.name == "heading":
            return math.degrees(value) % 360.0
        return value * self.to_mavlink


def _servo(n: int) -> Channel:
    return Channel(f"servo{n}", "us", "SERVO_OUTPUT_RAW", f"servo{n}_raw", "us", 1.0)


# ArduSub's pilot input arrives as RC channels 1-6 in this order.
PILOT_AXES = ("pitch", "roll", "throttle", "yaw", "forward", "lateral")


def _pilot(n: int, axis: str) -> Channel:
    return Channel(f"pilot_{axis}", "us", "RC_CHANNELS", f"chan{n}_raw", "us", 1.0)


_CHANNELS: tuple[Channel, ...] = (
    Channel("roll", "rad", "ATTITUDE", "roll", "rad", 1.0, angle=True),
    Channel("pitch", "rad", "ATTITUDE", "pitch", "rad", 1.0, angle=True),
    Channel("yaw", "rad", "ATTITUDE", "yaw", "rad", 1.0, angle=True),
    Channel("roll_rate", "rad/s", "ATTITUDE", "rollspeed", "rad/s", 1.0),
    Channel("pitch_rate", "rad/s", "ATTITUDE", "pitchspeed", "rad/s", 1.0),
    Channel("yaw_rate", "rad/s", "ATTITUDE", "yawspeed", "rad/s", 1.0),
    Channel("heading", "rad", "VFR_HUD", "heading", "deg", math.degrees(1.0), angle=True),
    Channel("groundspeed", "m/s", "VFR_HUD", "groundspeed", "m/s", 1.0),
    Channel("climb", "m/s", "VFR_HUD", "climb", "m/s", 1.0),  # positive up, as VFR_HUD has it
    Channel("depth", "m", "GLOBAL_POSITION_INT", "relative_alt", "mm", -1000.0),
    Channel("vn", "m/s", "GLOBAL_POSITION_INT", "vx", "cm/s", 100.0),
    Channel("ve", "m/s", "GLOBAL_POSITION_INT", "vy", "cm/s", 100.0),
    Channel("vd", "m/s", "GLOBAL_POSITION_INT", "vz", "cm/s", 100.0),
    Channel("battery_voltage", "V", "SYS_STATUS", "voltage_battery", "mV", 1000.0),
    Channel("battery_current", "A", "SYS_STATUS", "current_battery", "cA", 100.0),
    # The autopilot's first and second barometers: on a BlueROV2 the enclosure's (air) and the depth sensor (water);
    # on some vehicles, ArduSub SITL among them, two water sensors. No residual of the twin's: the depths test's.
    Channel("pressure", "Pa", "SCALED_PRESSURE", "press_abs", "hPa", 0.01),
    Channel("pressure2", "Pa", "SCALED_PRESSURE2", "press_abs", "hPa", 0.01),
    # The magnetic field the autopilot's first compass reads, in its own frame (RAW_IMU, mGauss). No residual of
    # the twin's: the compass test's.
    Channel("mag_x", "T", "RAW_IMU", "xmag", "mG", 1e7),
    Channel("mag_y", "T", "RAW_IMU", "ymag", "mG", 1e7),
    Channel("mag_z", "T", "RAW_IMU", "zmag", "mG", 1e7),
    *(_servo(n) for n in range(1, 9)),
    *(_pilot(n, axis) for n, axis in enumerate(PILOT_AXES, start=1)),
)

CHANNELS: dict[str, Channel] = {c.name: c for c in _CHANNELS}
SERVO_CHANNELS: tuple[str, ...] = tuple(f"servo{n}" for n in range(1, 9))
# How many of those outputs drive a thruster in each ArduSub frame AURA models.
FRAME_THRUSTERS: dict[str, int] = {"vectored": 6, "vectored_6dof": 8}
# The thrusters that push in the horizontal plane (and turn the vehicle) and those that push up or down, in both
# ArduSub frames AURA models.
HORIZONTAL_SERVOS: tuple[str, ...] = SERVO_CHANNELS[:4]
# How each of those turns the vehicle (AP_Motors6DOF's yaw factors, MOT_n_DIRECTION normal): +1 pushes the nose right
# for a positive output.
HORIZONTAL_YAW: tuple[float, ...] = (1.0, -1.0, -1.0, 1.0)
VERTICAL_SERVOS: tuple[str, ...] = SERVO_CHANNELS[4:]
# How each of those lifts the vehicle: AP_Motors6DOF's throttle factor is -1 for every vertical motor of both frames
# (MOT_n_DIRECTION normal), so an output above neutral pushes the vehicle down.
VERTICAL_LIFT = -1.0
PILOT_CHANNELS: tuple[str, ...] = tuple(f"pilot_{axis}" for axis in PILOT_AXES)
PRESSURE_CHANNELS: tuple[str, ...] = ("pressure", "pressure2")
FIELD_CHANNELS: tuple[str, ...] = ("mag_x", "mag_y", "mag_z")
# What the twin does not model: read by the tests of the vehicle's own sensors against each other.
SENSOR_CHANNELS: tuple[str, ...] = PRESSURE_CHANNELS + FIELD_CHANNELS


def channel(name: str) -> Channel:
    try:
        return CHANNELS[name]
    except KeyError:
        raise ValueError(f"unknown channel {name!r}; known: {', '.join(CHANNELS)}") from None


def wrap_angle(x: float) -> float:
    """An angle difference folded into [-pi, pi)."""
    return (x + math.pi) % (2.0 * math.pi) - math.pi


def manual_control_to_rc(
    x: float, y: float, z: float, r: float, *, gain: float = 0.5, pitch: float | None = None, roll: float | None = None
) -> tuple[float, float, float, float, float, float]:
    """MANUAL_CONTROL as ArduSub turns it into its RC 1-6 (pitch, roll, throttle, yaw, forward, lateral), µs.

    x (forward), y (lateral), r (yaw) and the optional pitch/roll extensions range -1000..1000, z (throttle)
    0..1000 with 500 neutral; full stick moves a channel 400 * gain µs from 1500 (JS_GAIN, 0.5 by
    default), clipped to 1100..1900.
    """
    scale = 0.4 * gain

    def us(v: float) -> float:
        return min(1900.0, max(1100.0, 1500.0 + v * scale))

    return (
        1500.0 if pitch is None else us(pitch),
        1500.0 if roll is None else us(roll),
        us(2.0 * (z - 500.0)),
        us(r),
        us(x),
        us(y),
    )
