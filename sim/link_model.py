"""What `aura telemetry` would publish for a simulated vehicle, without MAVLink in between.

`LinkModel(frame=...)` turns the Simulation's Samples into `aura.telemetry/1` payloads the way the real
link delivers them: each MAVLink message arrives at its own rate (by default ArduSub's as a ground
station that asks for nothing records them: ATTITUDE 20 Hz, SERVO_OUTPUT_RAW and RC_CHANNELS only 2 Hz;
`requested_rates` gives them once `aura telemetry` has asked, as it does), and each published sample
carries the latest value of every channel with its age. The twin's tests and benchmark and the in-process
pipeline use it to feed simulated "real" telemetry without a bus or a socket.
"""

import math
from collections.abc import Mapping

from aura.common.channels import CHANNELS, PILOT_CHANNELS, SERVO_CHANNELS
from aura.common.schemas import Reading, Telemetry
from aura.common.vehicle.controller import MODE_NUMBERS
from aura.sim.simulation import Sample

# Hz per message, as a QGroundControl tlog of real ArduSub shows them (../shared/data/ardusub/README.md).
ARDUSUB_RATES: Mapping[str, float] = {
    "HEARTBEAT": 1.0,
    "ATTITUDE": 20.0,
    "VFR_HUD": 10.0,
    "GLOBAL_POSITION_INT": 3.0,
    "SERVO_OUTPUT_RAW": 2.0,
    "RC_CHANNELS": 2.0,
    "SYS_STATUS": 1.0,
}
# Every message at 50 Hz: for tests that want the twin fed as fast as it steps.
FAST_RATES: Mapping[str, float] = dict.fromkeys(ARDUSUB_RATES, 50.0)


def requested_rates(hz: float = 10.0) -> dict[str, float]:
    """The rates once `aura telemetry` has asked for its messages at `hz` (its stream_rate), as it does on
    joining the link; the heartbeat keeps its own 1 Hz."""
    return {msg: 1.0 if msg == "HEARTBEAT" else hz for msg in ARDUSUB_RATES}


def sample_values(sample: Sample) -> dict[str, float]:
    """Every channel's SI value in a Sample, as the vehicle reports it (its measurements, not the truth)."""
    m = sample.measured
    values = {
        "roll": m.roll,
        "pitch": m.pitch,
        "yaw": m.yaw,
        "roll_rate": m.p,
        "pitch_rate": m.q,
        "yaw_rate": m.r,
        "heading": m.heading,
        "groundspeed": math.hypot(m.vn, m.ve),
        "climb": m.climb,
        "depth": m.depth,
        "vn": m.vn,
        "ve": m.ve,
        "vd": m.vd,
        "battery_voltage": m.voltage,
        "battery_current": m.current,
    }
    values.update(zip(SERVO_CHANNELS, sample.servo, strict=False))
    values.update(zip(PILOT_CHANNELS, sample.rc, strict=False))
    return values


class LinkModel:
    """Samples in, Telemetry out at `publish_hz`, each value as fresh as its message's rate allows."""

    def __init__(
        self,
        *,
        frame: str | None = None,
        vehicle: str = "rov1",
        rates: Mapping[str, float] = ARDUSUB_RATES,
        publish_hz: float = 10.0,
    ) -> None:
        if publish_hz <= 0 or any(r <= 0 for r in rates.values()):
            raise ValueError("rates must be positive")
        self.frame = frame
        self.vehicle = vehicle
        self.rates = dict(rates)
        self.publish_period = 1.0 / publish_hz
        self._next_publish: float | None = None
        self._next: dict[str, float] = {}
        self._latest: dict[str, tuple[float, float]] = {}  # channel → (value, time it arrived)
        self._mode: tuple[str, bool] | None = None
        self._seq = 0

    def __call__(self, sample: Sample) -> Telemetry | None:
        t = sample.t
        values = sample_values(sample)
        for msg, rate in self.rates.items():
            due = self._next.get(msg, t)
            if t + 1e-9 < due:
                continue
            self._next[msg] = due + 1.0 / rate if due + 1.0 / rate > t else t + 1.0 / rate
            if msg == "HEARTBEAT":
                self._mode = (sample.mode, sample.armed)
                continue
            for name, value in values.items():
                if CHANNELS[name].mavlink_msg == msg:
                    self._latest[name] = (value, t)
        if self._next_publish is None:
            self._next_publish = t
        if t + 1e-9 < self._next_publish:
            return None
        self._next_publish += self.publish_period
        self._seq += 1
        mode, armed = self._mode if self._mode is not None else (None, None)
        readings = {}
        for name, (value, since) in self._latest.items():
            ch = CHANNELS[name]
            readings[name] = Reading(value=value, msg=ch.mavlink_msg, field=ch.field, unit=ch.unit, age=t - since)
        return Telemetry(
            vehicle=self.vehicle,
            t=t,
            seq=self._seq,
            source="real",
            mode=mode,
            mode_number=MODE_NUMBERS.get(mode) if mode else None,
            armed=armed,
            frame=self.frame,
            values=readings,
        )
