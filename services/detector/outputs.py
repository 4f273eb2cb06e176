"""The outputs test: in a held mode under unchanged sticks, the autopilot's own thruster outputs must not step away
from where they settled.

A stabilising autopilot hides some faults from the vehicle's motion: in ALT_HOLD a dead vertical thruster rolls the
vehicle, the attitude controller levels it again within a fraction of a second, and what stays is the controller's
answer, the other thrusters' outputs moved to make up for the lost one (ArduSub SITL: servo5 +40 µs, the roll within a
degree). A buoyancy change is held the same way by the depth controller (both vertical outputs -113 µs, the depth
within 2 cm). The twin cannot see this on a vehicle it has not been fitted to (it flies on those very outputs), but the
autopilot's answer is a change: with the sticks and the mode held, the outputs settle and then only wander.

The test compares the mean of the frame's thruster outputs over the last `short_s` with their mean over a baseline
`gap_s` before it, both inside one stretch of unchanged mode and pilot channels that has lasted `settle_s` before the
baseline starts (ArduSub's heading and depth integrators are still moving the outputs several seconds after a stick
change). The step is measured against the baseline's own wander, its covariance over the outputs plus `floor_us`² on
each (SERVO_OUTPUT_RAW's resolution is 1 µs; an output that does not move at all, as in MANUAL, is not infinitely
sure): MD² = dᵀ (C + floor² I)⁻¹ d. The covariance is what tells the depth controller's common-mode wander of the
vertical outputs apart from a differential step between them, which it never makes of itself.

Its MD² is not chi-squared (the covariance is estimated on a few seconds of slow wander), so its threshold is its own,
set from nominal running (`[detector] outputs_threshold`, EVALUATION.md). It needs no twin; in MANUAL, where the
outputs are the sticks, it is silent.
"""

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from aura.common.channels import FRAME_THRUSTERS, PILOT_CHANNELS, SERVO_CHANNELS
from aura.common.schemas import Telemetry
from aura.services.detector.hold import fresh_values


@dataclass(frozen=True)
class OutputsSettings:
    floor_us: float = 1.0
    short_s: float = 0.3
    gap_s: float = 0.5
    baseline_s: float = 5.0
    settle_s: float = 6.0
    stick_us: float = 5.0  # a pilot channel this far from where the stretch began starts a new stretch
    min_samples: int = 20  # in the baseline


@dataclass(frozen=True)
class OutputsStep:
    """The outputs' step: MD², and each output's mean over the baseline and now and its wander over the baseline."""

    md2: float
    before: dict[str, float]
    now: dict[str, float]
    spread: dict[str, float]
    parts: dict[str, float]  # d_i ((C + floor² I)⁻¹ d)_i: each output's part of MD²

    def contributions(self) -> dict[str, float]:
        """Each output's share of MD², negatives clipped."""
        parts = {name: max(0.0, p) for name, p in self.parts.items()}
        total = sum(parts.values())
        return {name: p / total for name, p in parts.items()} if total > 0.0 else {}


class OutputsTest:
    def __init__(self, frame: str, settings: OutputsSettings = OutputsSettings(), max_age_s: float = 1.0) -> None:
        if frame not in FRAME_THRUSTERS:
            raise ValueError(f"frame {frame!r} unknown; valid: {', '.join(FRAME_THRUSTERS)}")
        self.settings = settings
        self.max_age_s = max_age_s
        self.outputs = SERVO_CHANNELS[:FRAME_THRUSTERS[frame]]
        self.reset()

    def reset(self) -> None:
        """Forget the stretch (a gate, a clock jump)."""
        self._rows: deque[tuple[float, list[float]]] = deque()
        self._start = math.inf  # when the stretch began
        self._mode: str | None = None
        self._sticks: list[float] | None = None

    def _same_stretch(self, real: Telemetry, sticks: list[float]) -> bool:
        if self._sticks is None or real.mode != self._mode:
            return False
        return max(abs(a - b) for a, b in zip(sticks, self._sticks, strict=True)) <= self.settings.stick_us

    def update(self, real: Telemetry) -> OutputsStep | None:
        """This sample's step, or None while the stretch has not lasted long enough (or a reading is missing)."""
        s = self.settings
        sticks = fresh_values(real, PILOT_CHANNELS, self.max_age_s)
        outputs = fresh_values(real, self.outputs, self.max_age_s)
        if sticks is None or outputs is None:
            self.reset()
            return None
        t = real.t
        if not self._same_stretch(real, sticks):
            self.reset()
            self._start, self._mode, self._sticks = t, real.mode, sticks
        rows = self._rows
        rows.append((t, outputs))
        baseline_start = t - s.short_s - s.gap_s - s.baseline_s
        while rows and rows[0][0] < baseline_start:
            rows.popleft()
        if baseline_start < self._start + s.settle_s:
            return None
        base = np.array([v for tr, v in rows if tr < t - s.short_s - s.gap_s])
        now = np.array([v for tr, v in rows if tr > t - s.short_s])
        if len(base) < s.min_samples or len(now) == 0:
            return None
        mean_base, mean_now = base.mean(axis=0), now.mean(axis=0)
        dev = base - mean_base
        cov = dev.T @ dev / len(base) + s.floor_us**2 * np.eye(len(self.outputs))
        d = mean_now - mean_base
        weighted = np.linalg.solve(cov, d)
        parts = d * weighted
        names = self.outputs
        return OutputsStep(
            md2=float(d @ weighted),
            before=dict(zip(names, mean_base.tolist(), strict=True)),
            now=dict(zip(names, mean_now.tolist(), strict=True)),
            spread=dict(zip(names, np.sqrt((dev**2).mean(axis=0)).tolist(), strict=True)),
            parts=dict(zip(names, parts.tolist(), strict=True)),
        )
