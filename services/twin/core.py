"""The digital twin: the vehicle model flown on the real vehicle's commands, predicting its state.

`Twin(params, settings).predict(real)` takes one `aura.telemetry/1` sample of the real vehicle and
returns the twin's sample for the same `t` (`source="twin"`), or None when it cannot predict that
sample (out of order, from another frame, or while the link is silent). Between two real samples the
twin steps its own MuJoCo plant at the control period with the inputs of the earlier sample held
(zero-order hold, causal).

Inputs. In `pilot` mode the pilot's six RC channels and the flight mode go through the ArduSub-like
controller, which flies on the twin's own state, so the servo outputs are part of the prediction. In
`servo` mode the real SERVO_OUTPUT_RAW drives the thrusters (open loop) and servo outputs are not
predicted. A mode the controller does not fly (POSHOLD, AUTO, ...) is driven as in `servo` mode for
as long as it lasts. Missing or non-finite inputs hold their last good value (neutral at first).

Re-anchoring policy (what keeps the nominal residual bounded and stationary without absorbing faults):

- What is re-anchored: only the kinematic state, from the real values that are fresh (age at most
  `max_age`) and finite among `settings.anchor`: attitude, body rates, depth, NED velocities (leave the
  velocities out for a vehicle that only dead-reckons them). The controller's integrators
  and the twin's servo outputs are never re-anchored: a fault the real controller compensates (a dead
  thruster in STABILIZE, lost buoyancy in ALT_HOLD) shows as servo residuals that persist however
  often the twin re-anchors. The controller's held heading and depth targets move with the state
  (target += real - twin), so re-anchoring changes what the twin believes, not what it was asked to do.
- When: on a fixed schedule, every `reanchor_period` seconds of vehicle time, whatever the residual
  says. The schedule never depends on the prediction error, so a fault cannot drive re-anchors (no
  storm, and the fault's residual is not reset more often than the nominal one), while the model's
  drift (integrated heading, depth and velocity errors of a vehicle that differs from its model) is
  cut off after at most one period: the residual restarts from the measurement noise at each anchor
  and its statistics are the same in every period, hence bounded and stationary over any duration.
  Events re-anchor too: the first sample, a mode change or arming (ArduSub captures its heading and
  depth targets from its state on entering a mode, so anchoring first makes the twin capture the same
  targets), a gap longer than `max_gap`, the link coming back after the telemetry said it was silent
  (silent samples are not predicted), a restart of the vehicle clock, a non-finite twin state, and
  the arrival of a state channel the last anchor lacked (a link's first samples often carry no state
  yet: this happens at most once per channel).
  Mode and arming events count only if the last re-anchor is at least `reanchor_min_interval` old; gaps
  are longer than that interval by configuration, and link returns and clock restarts each need a
  silence or a jump of the clock first, so bad input cannot make the twin re-anchor sample after sample.
- Targets: when the pilot releases the yaw stick in STABILIZE or ALT_HOLD, or the throttle in ALT_HOLD
  (`retarget_on_release`), ArduSub captures its heading or depth target from its state; a twin that had
  drifted through a long turn would capture its own heading, tens of degrees off, and hold it until the
  next anchor. So on a release the twin adopts the real heading (depth) alone, its target moving with
  it, and captures the real vehicle's target. Like a mode change this is an event of the pilot's
  commands, never of the residual, and it touches no integrator; it is not a re-anchor (the sample is
  evaluated, the schedule runs on, and its `adopted` names what was taken).
- A re-anchoring sample (`reanchored=True`) carries the state the twin adopted (the real one where it
  was fresh): its state residual is zero by construction, and a detector should leave it out.

Bad input never raises: an out-of-order sample is dropped, a frame mismatch refused, NaN and missing
values are treated as absent, an unknown mode switches to servo drive; each kind gets one log line
(`aura.common.logs.Throttled`).
"""

import copy
import logging
import math
from collections import Counter
from dataclasses import dataclass

from aura.common.channels import CHANNELS, PILOT_CHANNELS, SERVO_CHANNELS, wrap_angle
from aura.common.logs import Throttled
from aura.common.schemas import Reading, Telemetry
from aura.common.vehicle import MODE_NUMBERS, MODES, Controller, Effects, Measured, Plant, TrueState, VehicleParams
from aura.common.vehicle.controller import rc_norm
from aura.services.twin.config import TwinSettings

log = logging.getLogger("aura.twin")

NEUTRAL_PWM = 1500.0
DEFAULT_VOLTAGE = 15.8  # a charged 4S pack, until the real vehicle reports its voltage
STATE_CHANNELS = (
    "roll", "pitch", "yaw", "roll_rate", "pitch_rate", "yaw_rate", "heading", "depth", "climb",
    "vn", "ve", "vd", "groundspeed",
)  # fmt: skip
_MODE_NAMES = {number: name for name, number in MODE_NUMBERS.items()}
# Per mode, the RC channels (0-based: pitch, roll, throttle, yaw, ...) whose release captures a held target.
HOLDS = {"STABILIZE": ((3, "yaw"),), "ALT_HOLD": ((2, "depth"), (3, "yaw"))}


@dataclass(frozen=True)
class Inputs:
    """What drives the twin between two real samples."""

    mode: str | None
    armed: bool
    rc: tuple[float, ...]
    servo: tuple[float, ...]
    drive: str  # "pilot" or "servo"
    voltage: float


def _reading(name: str, value: float) -> Reading:
    ch = CHANNELS[name]
    return Reading(value=value, msg=ch.mavlink_msg, field=ch.field, unit=ch.unit)


class Twin:
    """The twin of one vehicle. Pure: Telemetry in, Telemetry out."""

    def __init__(self, params: VehicleParams, settings: TwinSettings) -> None:
        if settings.frame is not None and settings.frame != params.frame:
            raise ValueError(
                f"twin frame {settings.frame} does not match parameter set {params.name} ({params.frame})"
            )
        self.params = params
        self.settings = settings
        self.plant = Plant(params, settings.physics_dt, settings.substeps)
        self.controller = Controller(params.frame, direction=params.directions)
        self.dt = self.plant.control_dt
        self.n = params.n_thrusters
        self._nominal = Effects(thruster_gain=[1.0] * self.n)
        self._anchor = frozenset(settings.anchor)
        self._warn = Throttled(log, settings.log_interval)
        self.tau = 0.0  # the twin's own time
        self.last_t: float | None = None
        self.last_anchor = -math.inf
        # Anchor channels the real sample lacked at the last re-anchor (the first samples of a link
        # often carry no state yet): the twin re-anchors as they become known, at most once per channel.
        self._unanchored: frozenset[str] = frozenset()
        self.inputs = Inputs(None, False, (NEUTRAL_PWM,) * 6, (NEUTRAL_PWM,) * self.n, settings.input,
                             DEFAULT_VOLTAGE)
        self._pending: list[float] | None = None  # controller output at tau, not yet applied
        self._before_pending: Controller | None = None
        self._seq = 0
        self._resync = False
        self.stats: Counter[str] = Counter()

    @property
    def policy(self) -> str:
        """The re-anchoring policy in one line, for the detector's calibration to record."""
        s = self.settings
        release = ",release" if s.retarget_on_release else ""
        return (f"period={s.reanchor_period:g}s,min_interval={s.reanchor_min_interval:g}s,"
                f"max_age={s.max_age:g}s{release}")

    @property
    def reanchors(self) -> int:
        return sum(v for k, v in self.stats.items() if k.startswith("reanchor:"))

    # --- the one entry point --------------------------------------------------------------------------

    def predict(self, real: Telemetry) -> Telemetry | None:
        self.stats["samples"] += 1
        if real.frame is not None and real.frame != self.params.frame:
            self.stats["refused:frame"] += 1
            self._warn.warning("frame", "real vehicle reports frame %s, the twin is %s (%s): not predicting",
                               real.frame, self.params.frame, self.params.name)
            return None
        if real.link == "silent":
            # The telemetry says the vehicle fell silent (its values are the last it told): nothing to
            # predict; the first sample after it re-anchors, since the vehicle went on without us.
            self.stats["skipped:silent"] += 1
            self._resync = True
            self._warn.warning("silent", "the real vehicle's link is silent: not predicting until it is back")
            return None
        t = real.t
        reason: str | None = None
        if self.last_t is None:
            reason = "start"
        elif self._resync and t >= self.last_t:
            reason = "link"
        elif t < self.last_t:
            if self.last_t - t <= self.settings.restart_after:
                self.stats["dropped:out_of_order"] += 1
                self._warn.warning("order", "real sample t=%.3f s is older than the last one (%.3f s): dropped",
                                   t, self.last_t)
                return None
            reason = "restart"
            self._warn.warning("restart", "vehicle time went back from %.3f to %.3f s: restarting the twin",
                               self.last_t, t)
        elif t - self.last_t > self.settings.max_gap:
            reason = "gap"
            self._warn.warning("gap", "no real sample for %.2f s (vehicle time): re-anchoring", t - self.last_t)
        inputs = self._read_inputs(real)
        if reason is None:
            self._advance_to(t)
            if not self._finite(self.plant.state()):
                reason = "diverged"
                self._warn.warning("diverged", "the twin's state became non-finite: re-anchoring")
            elif (inputs.mode, inputs.armed) != (self.inputs.mode, self.inputs.armed):
                if t - self.last_anchor >= self.settings.reanchor_min_interval:
                    reason = "mode" if inputs.mode != self.inputs.mode else "arming"
            elif self.settings.reanchor_period > 0 and t - self.last_anchor >= self.settings.reanchor_period:
                reason = "scheduled"
            elif any(self._fresh(real, name) is not None for name in self._unanchored):
                reason = "complete"
        self.last_t = t
        self._resync = False
        adopted: tuple[str, ...] = ()
        if reason is not None:
            self._reanchor(real, reason)
        else:
            adopted = self._retarget(real, self._released(inputs))
        self.inputs = inputs
        servo = self._control_now()
        out = self._telemetry(real, servo, reanchored=reason is not None, adopted=adopted)
        if self.settings.follow:
            self._follow(real)
        return out

    # --- inputs ---------------------------------------------------------------------------------------

    def _value(self, real: Telemetry, name: str) -> float | None:
        reading = real.values.get(name)
        if reading is None:
            return None
        if not math.isfinite(reading.value):
            self.stats["bad:non_finite"] += 1
            self._warn.warning("nan", "real %s is %r: treated as missing", name, reading.value)
            return None
        return reading.value

    def _recent(self, real: Telemetry, name: str) -> float | None:
        """The real reading of `name` if it is finite and no older than `max_age`."""
        reading = real.values.get(name)
        if reading is None or reading.age > self.settings.max_age:
            return None
        return self._value(real, name)

    def _fresh(self, real: Telemetry, name: str) -> float | None:
        return self._recent(real, name) if name in self._anchor else None

    def _read_inputs(self, real: Telemetry) -> Inputs:
        held = self.inputs
        mode = real.mode
        if mode is None:
            mode = held.mode if real.mode_number is None else _MODE_NAMES.get(real.mode_number, held.mode)
        armed = held.armed if real.armed is None else real.armed
        rc = tuple(v if (v := self._value(real, name)) is not None else old
                   for name, old in zip(PILOT_CHANNELS, held.rc, strict=True))
        servo = tuple(v if (v := self._value(real, name)) is not None else old
                      for name, old in zip(SERVO_CHANNELS, held.servo, strict=False))
        voltage = self._value(real, "battery_voltage")
        drive = self.settings.input
        if drive == "pilot" and mode not in MODES:
            drive = "servo"
            self._warn.warning(f"mode:{mode}", "mode %s is not one the twin's controller flies (%s): "
                               "driving the twin with the real servo outputs while it lasts", mode, ", ".join(MODES))
        return Inputs(mode, armed, rc, servo, drive, held.voltage if voltage is None or voltage <= 0 else voltage)

    def _released(self, inputs: Inputs) -> tuple[str, ...]:
        """The held targets ArduSub captures between the last inputs and these because the pilot let go of
        their stick: "yaw" (the heading, in STABILIZE and ALT_HOLD), "depth" (in ALT_HOLD)."""
        held = self.inputs
        if (not self.settings.retarget_on_release or inputs.drive != "pilot" or not inputs.armed
                or held.mode != inputs.mode or inputs.mode not in HOLDS):
            return ()
        deadzone = self.controller.gains.stick_deadzone
        return tuple(target for ch, target in HOLDS[inputs.mode]
                     if abs(rc_norm(held.rc[ch])) > deadzone >= abs(rc_norm(inputs.rc[ch])))

    # --- stepping -------------------------------------------------------------------------------------

    def _control(self) -> list[float]:
        i = self.inputs
        if i.drive == "servo":
            return list(i.servo)
        s = self.plant.state()
        m = Measured(s.roll, s.pitch, s.yaw, s.p, s.q, s.r, s.depth, -s.vd)
        return self.controller.update(i.mode or "MANUAL", i.armed, i.rc, m, self.dt)

    def _advance_to(self, t: float) -> None:
        while self.tau < t - 0.5 * self.dt:
            pwm = self._pending if self._pending is not None else self._control()
            self._pending = self._before_pending = None
            self.plant.advance(pwm, self.inputs.voltage, self._nominal)
            self.tau += self.dt

    def _control_now(self) -> list[float]:
        """The output for the current inputs at tau; computed once per control period (a second sample
        within the same period recomputes it from the controller as it was, so nothing integrates twice)."""
        if self._before_pending is not None:
            self.controller = self._before_pending
        self._before_pending = copy.copy(self.controller)
        self._pending = self._control()
        return self._pending

    # --- re-anchoring ---------------------------------------------------------------------------------

    @staticmethod
    def _finite(s: TrueState) -> bool:
        return all(math.isfinite(x) for x in (s.depth, s.roll, s.pitch, s.yaw, s.p, s.q, s.r, s.vn, s.ve, s.vd))

    def _reanchor(self, real: Telemetry, reason: str) -> None:
        s = self.plant.state()
        if not self._finite(s):
            s = TrueState(*(0.0,) * 15)
        def pick(name: str, twin: float) -> float:
            v = self._fresh(real, name)
            return twin if v is None else v
        roll, pitch, yaw = pick("roll", s.roll), pick("pitch", s.pitch), pick("yaw", s.yaw)
        depth = pick("depth", s.depth)
        climb = self._fresh(real, "climb")
        vd = pick("vd", s.vd if climb is None else -climb)
        self._move_targets(wrap_angle(yaw - s.yaw), depth - s.depth)
        if reason in ("start", "restart"):
            self.controller.reset()
        self.plant.set_state(
            north=s.north, east=s.east, depth=depth, roll=roll, pitch=pitch, yaw=yaw,
            rates=(pick("roll_rate", s.p), pick("pitch_rate", s.q), pick("yaw_rate", s.r)),
            velocity_ned=(pick("vn", s.vn), pick("ve", s.ve), vd),
        )  # fmt: skip
        if reason in ("start", "restart", "gap", "link"):
            self.tau = real.t
        self._pending = self._before_pending = None
        self.last_anchor = real.t
        self._unanchored = frozenset(name for name in self._anchor if self._fresh(real, name) is None)
        self.stats[f"reanchor:{reason}"] += 1

    def _follow(self, real: Telemetry) -> None:
        """Take the real attitude channels of `settings.follow` (after the prediction was sent: the twin flies on
        from them, its other state its own)."""
        s = self.plant.state()
        if not self._finite(s):
            return

        def pick(name: str, twin: float) -> float:
            v = self._recent(real, name) if name in self.settings.follow else None
            return twin if v is None else v
        self.plant.set_state(
            north=s.north, east=s.east, depth=s.depth, roll=pick("roll", s.roll), pitch=pick("pitch", s.pitch),
            yaw=s.yaw, rates=(pick("roll_rate", s.p), pick("pitch_rate", s.q), s.r), velocity_ned=(s.vn, s.ve, s.vd),
        )  # fmt: skip

    def _move_targets(self, yaw_shift: float, depth_shift: float) -> None:
        """The controller's held heading and depth targets move with the state the twin adopts."""
        c = self.controller
        if c.yaw_target is not None:
            c.yaw_target = wrap_angle(c.yaw_target + yaw_shift)
        if c.depth_target is not None:
            c.depth_target += depth_shift

    def _retarget(self, real: Telemetry, released: tuple[str, ...]) -> tuple[str, ...]:
        """Adopt the real heading (depth) where the pilot just released its stick, the controller's target
        moving with it: the twin then captures the target the real vehicle captured. Only that state is
        adopted (the velocities of a vehicle changing sticks are the worst moment to take stale readings).
        Returns the state channels adopted."""
        if not released:
            return ()
        s = self.plant.state()
        yaw = self._fresh(real, "yaw") if "yaw" in released else None
        depth = self._fresh(real, "depth") if "depth" in released else None
        if yaw is None and depth is None:
            return ()
        self._move_targets(0.0 if yaw is None else wrap_angle(yaw - s.yaw), 0.0 if depth is None else depth - s.depth)
        self.plant.set_state(
            north=s.north, east=s.east, depth=s.depth if depth is None else depth, roll=s.roll, pitch=s.pitch,
            yaw=s.yaw if yaw is None else yaw, rates=(s.p, s.q, s.r), velocity_ned=(s.vn, s.ve, s.vd),
        )  # fmt: skip
        self._pending = self._before_pending = None
        self.stats["retarget:" + "+".join(released)] += 1
        return tuple(name for name, v in (("yaw", yaw), ("depth", depth)) if v is not None)

    # --- output ---------------------------------------------------------------------------------------

    def _telemetry(self, real: Telemetry, servo: list[float], *, reanchored: bool,
                   adopted: tuple[str, ...]) -> Telemetry:
        s = self.plant.state()
        values = {
            "roll": s.roll, "pitch": s.pitch, "yaw": s.yaw,
            "roll_rate": s.p, "pitch_rate": s.q, "yaw_rate": s.r,
            "heading": s.yaw % (2.0 * math.pi), "depth": s.depth, "climb": -s.vd,
            "vn": s.vn, "ve": s.ve, "vd": s.vd, "groundspeed": math.hypot(s.vn, s.ve),
        }  # fmt: skip
        readings = {name: _reading(name, v) for name, v in values.items()}
        if self.inputs.drive == "pilot":
            for name, v in zip(SERVO_CHANNELS, servo, strict=False):
                readings[name] = _reading(name, v)
        self._seq += 1
        mode = self.inputs.mode
        return Telemetry(
            vehicle=real.vehicle,
            t=real.t,
            seq=self._seq,
            source="twin",
            mode=mode,
            mode_number=MODE_NUMBERS.get(mode) if mode else None,
            armed=self.inputs.armed,
            frame=self.params.frame,
            values=readings,
            reanchored=reanchored,
            adopted=list(adopted),
        )
