"""An ArduSub-like controller for MANUAL, STABILIZE and ALT_HOLD on the pilot's six RC channels.

It flies on the MEASURED state, as ArduSub flies on its EKF: a biased compass or a drifting depth
sensor makes the vehicle really follow the wrong value.
"""

import math
from dataclasses import dataclass

from aura.common.vehicle.mixer import Mixer

MODES = ("MANUAL", "STABILIZE", "ALT_HOLD")
# ArduSub's custom mode numbers (HEARTBEAT.custom_mode).
MODE_NUMBERS = {"STABILIZE": 0, "ACRO": 1, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "CIRCLE": 7,
                "SURFACE": 9, "POSHOLD": 16, "MANUAL": 19, "MOTOR_DETECT": 20, "SURFTRAK": 21}
RC_NEUTRAL = 1500.0
RC_HALF_RANGE = 400.0
NEUTRAL_RC = (1500.0,) * 6


@dataclass(frozen=True)
class Gains:
    """Loop gains, in ArduSub's spirit (angle P → rate PI → motor demand; depth P → climb PI)."""

    angle_p: float = 3.0
    rate_rp_p: float = 0.2
    rate_rp_i: float = 0.1
    rate_yaw_p: float = 0.25
    rate_yaw_i: float = 0.05
    depth_p: float = 1.0  # m/s per m
    climb_p: float = 0.6  # throttle per m/s
    climb_i: float = 0.4  # throttle per m
    angle_max: float = math.radians(30.0)
    yaw_rate_max: float = math.radians(90.0)
    climb_rate_max: float = 0.5  # PILOT_SPEED_UP/DN, m/s
    stick_deadzone: float = 0.05
    i_max: float = 0.5


@dataclass(frozen=True, slots=True)
class Measured:
    """What the controller sees (radians, rad/s, m with depth positive down, m/s with climb up)."""

    roll: float
    pitch: float
    yaw: float
    p: float
    q: float
    r: float
    depth: float
    climb: float


def rc_norm(rc: float) -> float:
    """RC_Channel::norm_input: 1100..1900 µs → -1..1 about 1500."""
    x = (rc - RC_NEUTRAL) / RC_HALF_RANGE
    return -1.0 if x < -1.0 else (1.0 if x > 1.0 else x)


def _wrap(x: float) -> float:
    return (x + math.pi) % (2.0 * math.pi) - math.pi


def _clip(x: float, lim: float) -> float:
    return -lim if x < -lim else (lim if x > lim else x)


class Controller:
    """`update(mode, armed, rc, measured, dt)` → servo PWMs (µs), one per motor."""

    def __init__(self, frame: str, gains: Gains | None = None, direction: tuple[float, ...] | None = None) -> None:
        self.mixer = Mixer(frame, direction)
        self.gains = gains or Gains()
        self.n = len(self.mixer.factors)
        self.reset()

    def reset(self, yaw: float | None = None, depth: float | None = None) -> None:
        """Forget integrators; hold `yaw` and `depth` (None: capture on the next update)."""
        self.yaw_target = yaw
        self.depth_target = depth
        self.i_roll = self.i_pitch = self.i_yaw = self.i_climb = 0.0
        self.mode = ""
        self.demand = (0.0,) * 6

    def update(self, mode: str, armed: bool, rc: tuple[float, ...], m: Measured, dt: float) -> list[float]:
        if not armed:
            self.reset()
            return [RC_NEUTRAL] * self.n
        if mode != self.mode:
            # ArduSub captures the current heading and depth on entering a mode.
            self.yaw_target, self.depth_target = m.yaw, m.depth
            self.i_roll = self.i_pitch = self.i_yaw = self.i_climb = 0.0
            self.mode = mode
        pitch_in, roll_in, thr_in, yaw_in, fwd_in, lat_in = (rc_norm(x) for x in rc[:6])
        g = self.gains
        if mode not in ("STABILIZE", "ALT_HOLD"):
            # MANUAL (and any mode this model does not fly): sticks straight to the mixer.
            self.demand = (roll_in, pitch_in, yaw_in, thr_in, fwd_in, lat_in)
            return self.mixer.pwm(self.demand)
        # Attitude: angle P → rate PI.
        roll_rate_t = g.angle_p * (roll_in * g.angle_max - m.roll)
        pitch_rate_t = g.angle_p * (pitch_in * g.angle_max - m.pitch)
        if abs(yaw_in) > g.stick_deadzone or self.yaw_target is None:
            yaw_rate_t = yaw_in * g.yaw_rate_max
            self.yaw_target = m.yaw
        else:
            yaw_rate_t = g.angle_p * _wrap(self.yaw_target - m.yaw)
        roll_out, self.i_roll = self._pi(roll_rate_t - m.p, self.i_roll, g.rate_rp_p, g.rate_rp_i, dt)
        pitch_out, self.i_pitch = self._pi(pitch_rate_t - m.q, self.i_pitch, g.rate_rp_p, g.rate_rp_i, dt)
        yaw_out, self.i_yaw = self._pi(yaw_rate_t - m.r, self.i_yaw, g.rate_yaw_p, g.rate_yaw_i, dt)
        throttle = thr_in
        if mode == "ALT_HOLD":
            if abs(thr_in) > g.stick_deadzone or self.depth_target is None:
                climb_t = thr_in * g.climb_rate_max
                self.depth_target = m.depth
            else:
                climb_t = _clip(g.depth_p * (m.depth - self.depth_target), g.climb_rate_max)
            throttle, self.i_climb = self._pi(climb_t - m.climb, self.i_climb, g.climb_p, g.climb_i, dt)
        self.demand = (roll_out, pitch_out, yaw_out, throttle, fwd_in, lat_in)
        return self.mixer.pwm(self.demand)

    def _pi(self, err: float, integ: float, kp: float, ki: float, dt: float) -> tuple[float, float]:
        integ = _clip(integ + ki * err * dt, self.gains.i_max)
        return _clip(kp * err + integ, 1.0), integ
