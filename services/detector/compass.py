"""The compass test: the strength of the magnetic field the vehicle's compass reads must hold still.

The Earth's field at a site is one vector. The vehicle turning, pitching or rolling only turns it in the compass's
frame, so its strength |B| holds still whatever the vehicle does (ArduSub SITL's nominal dives, 0.4 h of turns,
transits and descents: about 461 mG, 0.3 mG spread). Steel nearby (a hull, a pile, a wreck), a magnet or a cable's
current adds a field of its own and |B| steps (SITL's 150 mG disturbance in a transit, F5: +92 mG within 0.2 s),
where the EKF takes seconds to turn its heading to the bent field and the vehicle's motion shows it later still
(F5 is the hold test's at 2.26 s).

The statistic is the step of |B|'s mean over the last `short_s` from its mean over the `baseline_s` before, in
units of the step's standard error (the baseline's spread per sample, `floor_t` at least), as the depths test's.
The thrusters' currents make a field of their own where the compass sits near the power wires, so the test judges
only within a stretch of held sticks (whose currents hold), and a step counts only as far as it reaches `min_step_t`
besides: the statistic is capped at `threshold` times the step over `min_step_t`, so both must be passed.
A vehicle whose autopilot does not send RAW_IMU has no reading, and the test stays silent.
"""

import math
from collections import deque
from dataclasses import dataclass

from aura.common.channels import FIELD_CHANNELS
from aura.common.schemas import FieldStep, Telemetry
from aura.services.detector.hold import fresh_values

# The event's channels: the compass's three axes alike (the strength is theirs together).
SHARES: dict[str, float] = dict.fromkeys(FIELD_CHANNELS, 1.0 / len(FIELD_CHANNELS))


@dataclass(frozen=True)
class CompassSettings:
    short_s: float = 0.3
    baseline_s: float = 5.0
    min_baseline: int = 30  # samples in the baseline (3 s at 10 Hz)
    min_now: int = 2  # samples in the last short_s
    floor_t: float = 1e-7  # the strength's spread per sample is at least this (1 mG, RAW_IMU's resolution)
    # The least step that counts (T): 15 mG, 3% of the Earth's field, 50 times the nominal spread on ArduSub SITL
    # and above what a thruster's current is likely to add near a compass that passed its calibration.
    min_step_t: float = 1.5e-6
    threshold: float = 8.0  # on |z|: [detector] compass_threshold


@dataclass(frozen=True)
class _Reading:
    t: float
    strength: float


class CompassTest:
    """`update(real, held_since)` each sample: the step of the field's strength, or None while it cannot judge."""

    def __init__(self, settings: CompassSettings | None = None, max_age_s: float = 0.5) -> None:
        self.settings = settings or CompassSettings()
        self.max_age_s = max_age_s
        self._readings: deque[_Reading] = deque()

    def reset(self) -> None:
        self._readings.clear()

    def update(self, real: Telemetry, held_since: float | None) -> FieldStep | None:
        s = self.settings
        values = fresh_values(real, FIELD_CHANNELS, self.max_age_s)
        if values is None:
            return None
        t = real.t
        self._readings.append(_Reading(t, math.sqrt(sum(v * v for v in values))))
        start = t - s.short_s - s.baseline_s
        while self._readings and self._readings[0].t < start:
            self._readings.popleft()
        if held_since is None or held_since > start:
            return None  # the sticks, and the thrusters' currents with them, moved within the span
        split = t - s.short_s
        before = [r.strength for r in self._readings if r.t <= split]
        now = [r.strength for r in self._readings if r.t > split]
        if len(before) < s.min_baseline or len(now) < s.min_now:
            return None
        mean_before, mean_now = sum(before) / len(before), sum(now) / len(now)
        variance = sum((x - mean_before) ** 2 for x in before) / (len(before) - 1)
        spread = max(math.sqrt(variance), s.floor_t)
        step = mean_now - mean_before
        z = step / (spread * math.sqrt(1.0 / len(now) + 1.0 / len(before)))
        # both the step's size and its z must pass: the smaller of the two, on z's scale
        z = math.copysign(min(abs(z), s.threshold * abs(step) / s.min_step_t), step)
        return FieldStep(before=mean_before, now=mean_now, z=z, spread=spread)
