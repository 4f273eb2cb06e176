"""The hold test: under a held command, the vehicle's own settled velocity must not change.

The twin residual carries each vehicle's own mismatch with the twin's model (a vehicle with twice the
twin's drag is slower in every transit), so the normative covariance, made over many vehicles, is
wide on the velocities, and a small steady fault (line caught on the frame, a weak thruster, a
current) hides inside it. A fault is a change, though: with the sticks held, the vehicle settles to a
velocity and stays there until something changes it. The hold test compares the vehicle's body-frame
horizontal velocity over the last `short_s` with its mean over a baseline `gap_s` before, both inside
one stretch of unchanged sticks that has lasted `settle_s` before the baseline starts. The difference,
in units of `sigma` (its spread in nominal running, which `aura bench detect` reports), gives
MD² = |d / sigma|² on two degrees of freedom, against the same chi-squared threshold as the residual.

It needs no twin, so the vehicle's own mismatch with the twin does not enter; it is silent while the
pilot moves the sticks, which is where the residual test does its work.

The horizontal thruster outputs are kept over the same spans and go with the change: under held sticks
only the heading controller moves them, so outputs that moved say a turning moment came with the change
(a weak thruster, an off-centre pull), and outputs that held say it did not (a current, symmetric drag).
"""

import math
from collections import deque
from dataclasses import dataclass

from aura.common.channels import HORIZONTAL_SERVOS
from aura.common.schemas import Telemetry
from aura.common.vehicle.frames import to_body

CHANNELS: tuple[str, str] = ("vn", "ve")  # the change is stated on these, in the payload's frame
HOLD_DOF = 2  # surge and sway


@dataclass(frozen=True)
class HoldSettings:
    sigma: float = 0.018  # m/s: the spread of the difference in nominal running
    short_s: float = 1.0
    gap_s: float = 0.5
    baseline_s: float = 3.0
    settle_s: float = 1.0
    min_samples: int = 20  # in the baseline


@dataclass(frozen=True)
class HoldChange:
    """The change of the settled velocity: body frame (surge, sway), m/s, and the heading it was seen at."""

    md2: float
    before: tuple[float, float]  # surge, sway over the baseline
    now: tuple[float, float]  # surge, sway over the last short_s
    yaw: float  # rad, of the sample the change was reckoned at

    @property
    def change_ne(self) -> tuple[float, float]:
        """The change rotated to north, east at that heading."""
        du, dv = self.now[0] - self.before[0], self.now[1] - self.before[1]
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return c * du - s * dv, s * du + c * dv

    def contributions(self) -> dict[str, float]:
        """The change's share of MD² on vn and ve."""
        n2, e2 = self.change_ne[0] ** 2, self.change_ne[1] ** 2
        total = n2 + e2
        return {CHANNELS[0]: n2 / total, CHANNELS[1]: e2 / total} if total > 0.0 else {}


def body_velocity(real: Telemetry, max_age_s: float) -> tuple[float, float, float] | None:
    """(surge, sway, yaw) from the real sample's north/east velocity and yaw, or None if any is missing."""
    values = fresh_values(real, ("vn", "ve", "yaw"), max_age_s)
    if values is None:
        return None
    vn, ve, yaw = values
    return *to_body(vn, ve, yaw), yaw


def fresh_values(real: Telemetry, names: tuple[str, ...], max_age_s: float) -> list[float] | None:
    values = []
    for name in names:
        reading = real.values.get(name)
        if reading is None or reading.age > max_age_s or not math.isfinite(reading.value):
            return None
        values.append(reading.value)
    return values


Row = tuple[float, float, float, tuple[float, ...]]  # t, surge, sway, the horizontal outputs (empty if unknown)


class _Window:
    """Samples with the running sums of their velocities: a stage of the hold test's pipeline."""

    def __init__(self) -> None:
        self.rows: deque[Row] = deque()
        self.u = 0.0
        self.v = 0.0

    def push(self, row: Row) -> None:
        self.rows.append(row)
        self.u += row[1]
        self.v += row[2]

    def pop(self) -> Row:
        row = self.rows.popleft()
        self.u -= row[1]
        self.v -= row[2]
        return row

    def older_than(self, t: float) -> bool:
        return bool(self.rows) and self.rows[0][0] < t

    def mean(self) -> tuple[float, float]:
        return self.u / len(self.rows), self.v / len(self.rows)

    def mean_outputs(self) -> dict[str, float]:
        """The horizontal outputs' means (reckoned only when an event asks: most samples never need them)."""
        if not self.rows:
            return {}
        return {name: sum(row[3][i] for row in self.rows) / len(self.rows) for i, name in enumerate(HORIZONTAL_SERVOS)}

    def spread_outputs(self) -> dict[str, float]:
        """The horizontal outputs' standard deviations: how much they wander of themselves."""
        if not self.rows:
            return {}
        means = self.mean_outputs()
        return {name: math.sqrt(sum((row[3][i] - means[name]) ** 2 for row in self.rows) / len(self.rows))
                for i, name in enumerate(HORIZONTAL_SERVOS)}


class HoldTest:
    def __init__(self, settings: HoldSettings = HoldSettings(), max_age_s: float = 1.0) -> None:
        self.settings = settings
        self.max_age_s = max_age_s
        # the last short_s, the gap, the baseline: each sample passes from one to the next as it ages
        self._now, self._gap, self._before = _Window(), _Window(), _Window()
        self._since = math.inf  # when the present stretch of unchanged sticks began
        self._start: float | None = None  # the first sample kept since the last reset
        self._outputs = True  # every sample of the stretch so far reported the horizontal outputs

    def reset(self) -> None:
        """Forget the stretch (a gate, a stick change, a clock jump)."""
        self._now, self._gap, self._before = _Window(), _Window(), _Window()
        self._since = math.inf
        self._start = None
        self._outputs = True

    def update(self, real: Telemetry, held_since: float | None) -> HoldChange | None:
        """This sample's change, or None while the sticks have not been held long enough.

        `held_since`: when the sticks last changed (vehicle time), or None when they are not known.
        """
        s = self.settings
        if held_since is None:
            self.reset()
            return None
        if held_since != self._since:
            self.reset()
            self._since = held_since
        reading = body_velocity(real, self.max_age_s)
        if reading is None:
            return None
        surge, sway, yaw = reading
        outputs = fresh_values(real, HORIZONTAL_SERVOS, self.max_age_s) if self._outputs else None
        self._outputs = outputs is not None
        t = real.t
        if self._start is None:
            self._start = t
        self._now.push((t, surge, sway, tuple(outputs or ())))
        while self._now.older_than(t - s.short_s + 1e-9):
            self._gap.push(self._now.pop())
        while self._gap.older_than(t - s.short_s - s.gap_s):
            self._before.push(self._gap.pop())
        baseline_start = t - s.short_s - s.gap_s - s.baseline_s
        while self._before.older_than(baseline_start):
            self._before.pop()
        if baseline_start < max(held_since, self._start) + s.settle_s or len(self._before.rows) < s.min_samples:
            return None
        b, n = self._before.mean(), self._now.mean()
        du, dv = n[0] - b[0], n[1] - b[1]
        return HoldChange(md2=(du * du + dv * dv) / (s.sigma * s.sigma), before=b, now=n, yaw=yaw)

    def outputs(self) -> tuple[dict[str, float], dict[str, float]]:
        """The horizontal outputs' means over the baseline and over the last short_s, as the last change was
        reckoned; empty when a sample of the stretch did not report them."""
        if not self._outputs:
            return {}, {}
        return self._before.mean_outputs(), self._now.mean_outputs()

    def spread(self) -> dict[str, float]:
        """The horizontal outputs' standard deviations over the baseline; empty as `outputs` is."""
        return self._before.spread_outputs() if self._outputs else {}
