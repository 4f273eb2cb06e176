"""Residuals r = x_real - x_twin over a state vector, and the pairing of real and twin samples on `t`.

Angles are compared with a wrapped difference (a heading of 359° against 1° is 2° apart). A value that
is absent on either side, not finite, or older than the configured age is missing: NaN in the vector,
never a made-up number; the detector then works on the channels that are present.

The heading residual, taken as it is (`integrated`), sums every yaw-rate error since the twin last took
the real heading: a vehicle that turns 5 % faster than its twin is 0.2 rad off after an 8 s turn, on a
vehicle that is fine. The yaw-rate residual already says that the two turn differently, and says it as
it happens. So by default (`rate_corrected`) the heading residual has the part the rate residuals
explain taken out: the heading-rate residual (from the body rates and attitude of each side), integrated
since the twin last took the real heading (a re-anchor, or a heading adopted on a stick release). What
is left is what the compass says and the gyros do not: a magnetic disturbance, a compass re-alignment.
"""

import math
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from aura.common.channels import FRAME_THRUSTERS, SERVO_CHANNELS, channel, wrap_angle
from aura.common.schemas import Reading, Telemetry

_BASE = ("roll", "pitch", "yaw", "roll_rate", "pitch_rate", "yaw_rate", "depth", "climb", "vn", "ve", "vd")
HEADING_RESIDUALS = ("integrated", "rate_corrected")


def check_heading(heading: str) -> None:
    """Raise ValueError unless `heading` names a way of building the heading residual."""
    if heading not in HEADING_RESIDUALS:
        raise ValueError(f"unknown heading residual {heading!r}; known: {', '.join(HEADING_RESIDUALS)}")


def default_channels(frame: str, twin_mode: str = "pilot") -> tuple[str, ...]:
    """The state vector for a frame: attitude, body rates, depth, climb, NED velocity, every servo output
    (in the twin's `servo` mode the servo outputs drive the twin instead of being predicted: left out).

    Heading and groundspeed are left out because they repeat yaw and the velocity (their covariance
    would be singular); the signature still reports them in the vehicle's terms.
    """
    try:
        n = FRAME_THRUSTERS[frame]
    except KeyError:
        raise ValueError(f"unknown frame {frame!r}; known: {', '.join(FRAME_THRUSTERS)}") from None
    return _BASE if twin_mode == "servo" else (*_BASE, *SERVO_CHANNELS[:n])


class ResidualBuilder:
    """Builds the residual vector of one (real, twin) pair; NaN marks a missing channel.

    A real value arrives with its age (SERVO_OUTPUT_RAW comes at 2 Hz, ATTITUDE at 20 Hz), while the
    twin predicts every channel for the sample's `t`. A real value measured `age` seconds ago is
    compared with the twin's value at that time, from the twin samples already seen, so that a
    manoeuvre does not show as a residual just because a message is slow.
    """

    def __init__(self, channels: Sequence[str], max_age_s: float = 1.0, align_tolerance_s: float = 0.06,
                 heading: str = "integrated") -> None:
        for name in channels:
            channel(name)  # unknown names fail here, once
        check_heading(heading)
        self.channels = tuple(channels)
        self._angle = tuple(channel(name).angle for name in self.channels)
        self.max_age_s = max_age_s
        self.align_tolerance_s = align_tolerance_s
        self._history: deque[Telemetry] = deque()
        corrected = heading == "rate_corrected" and "yaw" in self.channels
        self._heading = _HeadingDrift(self.channels.index("yaw"), max_age_s) if corrected else None

    def _twin_at(self, t: float) -> Telemetry | None:
        best, gap = None, self.align_tolerance_s
        for past in reversed(self._history):
            d = abs(past.t - t)
            if d <= gap:
                best, gap = past, d
            elif past.t < t:
                break
        return best

    def build(self, real: Telemetry, twin: Telemetry) -> np.ndarray:
        hist = self._history
        if hist and twin.t < hist[-1].t:
            hist.clear()  # the clock went back
        hist.append(twin)
        while hist[0].t < twin.t - self.max_age_s - self.align_tolerance_s:
            hist.popleft()
        out = np.empty(len(self.channels))
        rv, max_age, tol = real.values, self.max_age_s, self.align_tolerance_s
        aligned: dict[float, Telemetry] = {}
        two_pi = 2.0 * math.pi
        for i, name in enumerate(self.channels):
            a = rv.get(name)
            if a is None or a.age > max_age:
                out[i] = math.nan
                continue
            source = twin
            if a.age > tol / 2.0:
                found = aligned.get(a.age)
                if found is None:
                    found = aligned[a.age] = self._twin_at(real.t - a.age) or twin
                source = found
            b = source.values.get(name)
            if b is None or b.age > max_age:
                out[i] = math.nan
                continue
            d = a.value - b.value
            if self._angle[i]:
                d = (d + math.pi) % two_pi - math.pi
            out[i] = d  # inf - inf and NaN stay NaN; an infinite residual is caught below
        if self._heading is not None:
            rate = rv.get("yaw_rate")
            # The twin's rates at the time the real ones were measured, as the loop found them.
            then = aligned.get(rate.age, twin) if rate is not None and rate.age > tol / 2.0 else twin
            self._heading.correct(out, real, twin, then)
        out[~np.isfinite(out)] = math.nan
        return out


def heading_rate(values: Mapping[str, Reading]) -> float | None:
    """How fast the heading turns (rad/s) from the body rates and attitude; the yaw rate alone where roll,
    pitch or the pitch rate are missing (they change it by a percent or two at a few degrees of tilt)."""
    r = values.get("yaw_rate")
    if r is None:
        return None
    roll, pitch, q = values.get("roll"), values.get("pitch"), values.get("pitch_rate")
    if roll is None or pitch is None or q is None:
        return r.value
    cos_pitch = math.cos(pitch.value)
    if abs(cos_pitch) < 0.2:
        return r.value  # near gimbal lock the Euler rates mean nothing
    return (q.value * math.sin(roll.value) + r.value * math.cos(roll.value)) / cos_pitch


class _HeadingDrift:
    """The heading-rate residual integrated since the twin last took the real heading (the `rate_corrected`
    heading residual subtracts it)."""

    def __init__(self, index: int, max_gap_s: float) -> None:
        self.index = index
        self.max_gap_s = max_gap_s
        self.drift = 0.0
        self._last: tuple[float, float] | None = None  # (measured at, heading-rate residual)

    def correct(self, out: np.ndarray, real: Telemetry, twin: Telemetry, twin_then: Telemetry) -> None:
        rate = real.values.get("yaw_rate")
        if rate is not None and rate.age > self.max_gap_s:
            rate = None
        mine, theirs = heading_rate(real.values), heading_rate(twin_then.values)
        d = mine - theirs if rate is not None and mine is not None and theirs is not None else math.nan
        if twin.reanchored or "yaw" in twin.adopted:
            # The heading residual restarts from the sensor noise here; after a re-anchor the rates do too.
            self.drift = 0.0
            self._last = None if rate is None else (real.t - rate.age, 0.0 if twin.reanchored else d)
        elif rate is not None and math.isfinite(d):
            t = real.t - rate.age
            last = self._last
            if last is not None and t - last[0] > self.max_gap_s:
                self._last = None  # a gap too long to integrate over: no heading until the twin takes it again
            elif last is not None and t > last[0]:
                self.drift += 0.5 * (last[1] + d) * (t - last[0])
                self._last = (t, d)
        if self._last is None or real.t - self._last[0] > self.max_gap_s:
            out[self.index] = math.nan
        else:
            out[self.index] = wrap_angle(out[self.index] - self.drift)


@dataclass
class PairResult:
    pairs: list[tuple[Telemetry, Telemetry]] = field(default_factory=list)
    unpaired_real: list[Telemetry] = field(default_factory=list)  # no twin came in time
    unpaired_twin: list[Telemetry] = field(default_factory=list)  # a twin sample with no real partner


class Pairer:
    """Matches real and twin samples whose `t` agree within a tolerance, whichever arrives first.

    The twin publishes with the real sample's timestamp, but the two keys are separate streams, so
    either may arrive first. Each stream comes in order of `t`, so a sample waiting for its partner is
    given up once the other stream has gone past it. A partner that is merely behind (a log replayed
    faster than the twin predicts) keeps it waiting; one that went silent is the service's to notice,
    on the wall clock, and `give_up` then lets its waiting samples go.
    """

    def __init__(self, tolerance_s: float = 0.005, max_waiting: int = 20_000) -> None:
        self.tolerance_s = tolerance_s
        self.max_waiting = max_waiting  # per stream: what a far-behind partner may leave in memory
        self._real: deque[Telemetry] = deque()
        self._twin: deque[Telemetry] = deque()
        self._latest_real = -math.inf
        self._latest_twin = -math.inf

    def feed(self, sample: Telemetry) -> PairResult:
        result = PairResult()
        is_real = sample.source == "real"
        mine, other = (self._real, self._twin) if is_real else (self._twin, self._real)
        partner = None
        if other and abs(other[0].t - sample.t) <= self.tolerance_s:  # the usual case: the oldest waiting
            partner = other.popleft()
        elif other:
            match = next((i for i, c in enumerate(other) if abs(c.t - sample.t) <= self.tolerance_s), None)
            if match is not None:
                partner = other[match]
                del other[match]
        if partner is None:
            mine.append(sample)
        else:
            result.pairs.append((sample, partner) if is_real else (partner, sample))
        if is_real:
            self._latest_real = max(self._latest_real, sample.t)
        else:
            self._latest_twin = max(self._latest_twin, sample.t)
        if self._real:
            self._let_go(self._real, self._latest_twin, result.unpaired_real)
        if self._twin:
            self._let_go(self._twin, self._latest_real, result.unpaired_twin)
        return result

    def _let_go(self, queue: deque[Telemetry], partner_latest: float, lonely: list[Telemetry]) -> None:
        """Samples the partner stream has gone past, and any beyond what may wait."""
        passed = partner_latest - self.tolerance_s
        while queue and (queue[0].t < passed or len(queue) > self.max_waiting):
            lonely.append(queue.popleft())

    def give_up(self, source: str) -> list[Telemetry]:
        """Every sample of one stream still waiting: its partner stream went silent."""
        queue = self._real if source == "real" else self._twin
        out = list(queue)
        queue.clear()
        return out

    def waiting(self, source: str) -> int:
        return len(self._real if source == "real" else self._twin)

    def reset(self) -> None:
        """Forget everything waiting (a vehicle reboot: time went backwards)."""
        self._real.clear()
        self._twin.clear()
        self._latest_real = self._latest_twin = -math.inf

    def latest(self, source: str) -> float:
        """The latest `t` seen on one stream (`real` or `twin`)."""
        return self._latest_real if source == "real" else self._latest_twin
