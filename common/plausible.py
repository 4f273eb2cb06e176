"""What a BlueROV2 can physically report, per channel, so that a frame with an impossible value is rejected whole.

A CRC only says the bytes arrived as sent: a buggy or hostile sender can send a roll of 1e38 rad, a depth of
1,000 km or a PWM of 60,000 µs with a valid CRC. Each channel of `aura.common.channels` gets the range (in its
SI unit) that the vehicle's sensors and outputs can give at all; a value outside it is a wrong unit, a bug or
forged, and the whole MAVLink message carrying it is a bad frame: counted, never a sample. The ranges are wide
on purpose (sensor limits, not what a dive is like), so a real vehicle in trouble is never filtered out.
"""

import math
from typing import Any

from aura.common.channels import CHANNELS, FIELD_CHANNELS

_PWM = (800.0, 2200.0)  # µs: every ESC and RC pulse ArduSub emits or reads lies in this band
_SPEED = 15.0  # m/s: ten times a BlueROV2's top speed; a bigger value is metres in a m/s field or worse
_RATE = 35.0  # rad/s: a 2000 deg/s gyro's full scale

RANGES: dict[str, tuple[float, float]] = {
    "roll": (-math.pi - 1e-3, math.pi + 1e-3),
    "pitch": (-math.pi - 1e-3, math.pi + 1e-3),
    "yaw": (-math.pi - 1e-3, 2 * math.pi + 1e-3),  # -pi..pi from ArduPilot; 0..2 pi from some senders
    "roll_rate": (-_RATE, _RATE),
    "pitch_rate": (-_RATE, _RATE),
    "yaw_rate": (-_RATE, _RATE),
    "heading": (0.0, 2 * math.pi + 1e-3),  # VFR_HUD.heading 0..360 degrees
    "groundspeed": (0.0, _SPEED),
    "climb": (-_SPEED, _SPEED),
    # Depth positive down: a vehicle rated for 300 m, with room for a bad home altitude; well above the surface
    # it cannot be.
    "depth": (-100.0, 2000.0),
    "vn": (-_SPEED, _SPEED),
    "ve": (-_SPEED, _SPEED),
    "vd": (-_SPEED, _SPEED),
    "battery_voltage": (3.0, 60.0),  # V: 1S at its emptiest to 14S full; volts sent as mV read as 0.016 V
    "battery_current": (-50.0, 300.0),  # A: eight T200 at full power draw about 200 A
    # Pa: a vacuum to about 1,000 m of water
    "pressure": (0.0, 1.1e7),
    "pressure2": (0.0, 1.1e7),
    # T: RAW_IMU's int16 mGauss, about 50 times the Earth's field either way
    **dict.fromkeys(FIELD_CHANNELS, (-3.3e-3, 3.3e-3)),
    **{name: _PWM for name in CHANNELS if name.startswith(("servo", "pilot_"))},
}
assert set(RANGES) == set(CHANNELS), "every channel needs its plausible range"


def out_of_range(channel: str, value: float) -> bool:
    """A value the vehicle cannot report on this channel (not finite, or outside its range)."""
    low, high = RANGES[channel]
    return not (math.isfinite(value) and low <= value <= high)


def describe(channel: str, value: float) -> str:
    ch = CHANNELS[channel]
    low, high = RANGES[channel]
    return (f"{ch.mavlink_msg}.{ch.field} = {value:.6g} {ch.unit} on {channel} "
            f"(plausible {low:.6g} to {high:.6g} {ch.unit})")


def check_message(msg: Any, fields: list[tuple[str, str, float]], absent: Any = None) -> tuple[
        dict[str, float], str | None]:
    """Each read channel's SI value of a message, or the reason it is a bad frame.

    ``fields`` is (channel, MAVLink field, factor: SI = raw / factor); ``absent(channel, raw)`` says a raw value
    means "no value" (a servo at 0, an unused RC channel), which is left out rather than judged.
    """
    values: dict[str, float] = {}
    for name, field, factor in fields:
        raw = getattr(msg, field, None)
        if raw is None or (absent is not None and absent(name, raw)):
            continue
        try:
            value = float(raw) / factor
        except (TypeError, ValueError, OverflowError):
            return {}, f"{msg.get_type()}.{field} is not a number ({raw!r})"
        if out_of_range(name, value):
            return {}, describe(name, value)
        values[name] = value
    return values, None
