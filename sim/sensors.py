"""ArduSub-like measurements of the true state, with noise from a seeded numpy Generator."""

import math
from dataclasses import dataclass

import numpy as np

from aura.common.vehicle.controller import Measured
from aura.common.vehicle.effects import Effects
from aura.common.vehicle.model import TrueState


@dataclass(frozen=True)
class Noise:
    """One standard deviation of each measurement (SI)."""

    attitude: float = math.radians(0.2)  # EKF roll/pitch
    heading: float = math.radians(0.5)  # EKF yaw (compass)
    rate: float = 0.005  # gyro, rad/s
    depth: float = 0.02  # EKF depth (GLOBAL_POSITION_INT.relative_alt)
    pressure_depth: float = 0.1  # raw SCALED_PRESSURE2 depth: about ±0.2 m
    climb: float = 0.01
    velocity: float = 0.03  # EKF NED velocity: dead reckoning on a vehicle with no DVL
    voltage: float = 0.02
    current: float = 0.05  # the power sense module's battery current, A
    # Each unit's reading is off by up to this fraction of the draw (shunt tolerance, an AMP_PERVLT
    # never calibrated): a detector may not trust the T200 table's current to better than that.
    current_gain: float = 0.1
    electronics: float = 0.4  # A drawn besides the thrusters (autopilot, computer, camera): what the real log idles at
    field: float = 3e-8  # T per axis of the compass (RAW_IMU): ArduSub SITL's |B| spreads 0.3 mG


QUIET = Noise(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, current=0.0, current_gain=0.0, field=0.0)
# The Earth's field at the dive site, north-east-down (T): 461 mG, dipping 64 degrees, as ArduSub SITL's site.
EARTH_FIELD_NED = (2.02e-5, 0.0, 4.14e-5)


@dataclass(frozen=True, slots=True)
class Measurement(Measured):
    """Measured: what the controller uses, plus what the telemetry reports besides."""

    heading: float  # rad in [0, 2 pi)
    pressure_depth: float
    vn: float
    ve: float
    vd: float
    voltage: float
    current: float  # battery current, A
    field: tuple[float, float, float]  # the compass's reading in the vehicle's frame, T


class Sensors:
    def __init__(self, rng: np.random.Generator, noise: Noise = Noise()) -> None:
        self.rng = rng
        self.noise = noise
        # The current sensor draws from a stream of its own, so that the other sensors' noise is the
        # same sequence whether or not the current is measured.
        self._power_rng = rng.spawn(1)[0]
        self._current_gain = 1.0 + float(self._power_rng.uniform(-noise.current_gain, noise.current_gain))
        self._field_rng = rng.spawn(1)[0]  # likewise the compass's
        self._sigma = (
            noise.attitude, noise.attitude, noise.heading, noise.rate, noise.rate, noise.rate,
            noise.depth, noise.pressure_depth, noise.climb, noise.velocity, noise.velocity, noise.velocity,
            noise.voltage,
        )  # fmt: skip

    def measure(self, s: TrueState, t: float, voltage: float, e: Effects, current: float = 0.0) -> Measurement:
        n = self.rng.standard_normal(13).tolist()
        sg = self._sigma
        drift = e.depth_drift_rate * max(0.0, t - e.depth_drift_since)
        roll, pitch = s.roll + sg[0] * n[0], s.pitch + sg[1] * n[1]
        yaw = (s.yaw + e.heading_bias + sg[2] * n[2] + math.pi) % (2.0 * math.pi) - math.pi
        # ArduSub's EKF gives VFR_HUD's climb and GLOBAL_POSITION_INT's vz from one vertical-velocity state that
        # follows the depth sensor (SITL: climb + vz = 0.000 +- 0.001 m/s through a depth drift), so both carry
        # the drift and the same noise. n[11] is still drawn: the other streams stay as they were.
        climb = -s.vd + e.depth_drift_rate * (t > e.depth_drift_since) + sg[8] * n[8]
        return Measurement(
            roll=roll,
            pitch=pitch,
            yaw=yaw,
            p=s.p + sg[3] * n[3],
            q=s.q + sg[4] * n[4],
            r=s.r + sg[5] * n[5],
            depth=s.depth - drift + sg[6] * n[6],
            climb=climb,
            heading=yaw % (2.0 * math.pi),
            pressure_depth=s.depth - drift + sg[7] * n[7],
            vn=s.vn + sg[9] * n[9],
            ve=s.ve + sg[10] * n[10],
            vd=-climb,
            voltage=voltage + sg[12] * n[12],
            current=max(0.0, self.noise.electronics + self._current_gain * current
                        + self.noise.current * float(self._power_rng.standard_normal())),
            field=self._field(roll, pitch, yaw),
        )  # fmt: skip

    def _field(self, roll: float, pitch: float, yaw: float) -> tuple[float, float, float]:
        """The Earth's field in the vehicle's frame at the attitude the EKF reports, so that the heading it gives and
        the compass agree (a heading bias turns both); the strength is the site's whatever the attitude."""
        n, e, d = EARTH_FIELD_NED
        cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
        cy, sy = math.cos(yaw), math.sin(yaw)
        # the transpose of the body-to-NED rotation (ZYX Euler angles)
        x = cp * cy * n + cp * sy * e - sp * d
        y = (sr * sp * cy - cr * sy) * n + (sr * sp * sy + cr * cy) * e + sr * cp * d
        z = (cr * sp * cy + sr * sy) * n + (cr * sp * sy - sr * cy) * e + cr * cp * d
        jitter = (self.noise.field * self._field_rng.standard_normal(3)).tolist()
        return x + jitter[0], y + jitter[1], z + jitter[2]
