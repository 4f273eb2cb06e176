"""The depths test: a vehicle with two water-pressure sensors must keep reading one depth on both.

ArduSub holds the depth its first barometer gives. A drifting depth sensor (a zero offset creeping, a damaged gel,
an I2C reading gone stale) is then held too: in ALT_HOLD the reported depth stays flat while the vehicle really
sinks or rises, and nothing the twin or the other tests see moves (ArduSub SITL, SIM_BARO_DRIFT 0.05 m/s: the
vertical outputs within 4 µs, the reported depth within 2 cm). A second water-pressure sensor is what shows it:
two sensors on one frame read the same water column, so their difference holds still whatever the vehicle does
(on ArduSub SITL's nominal dives, 0.5 h of descents, turns and transits: its mean within 0.3 hPa, white noise of
11.7 hPa a sample at 10 Hz), and a drift of either parts them (0.05 m/s: 4.9 hPa/s).

A BlueROV2's first barometer is inside the enclosure (air, about 1005 hPa whatever the depth; so is AURA's
simulator's), its second the depth sensor. So the test first decides from the data whether the vehicle has two
water sensors: each sensor's pressure regressed on the reported depth over the dive must rise at water's rho g
(`slope_tolerance` either way) over at least `min_span_m` of depth. Until both do, it is silent; once both have,
it stays armed (a sensor that drifts later is still a water sensor).

The statistic is the step of the difference's mean over the last `short_s` from its mean over the `baseline_s`
before, in units of the step's standard error (the baseline's spread per sample, `floor_pa` at least): z =
(mean_now - mean_base) / (s sqrt(1/n_now + 1/n_base)), about N(0, 1) under white noise. Its threshold is its own,
on |z| (`[detector] depths_threshold`, EVALUATION.md). A ramp of rate a under noise sigma per sample at 10 Hz
reaches z = a (tau - W/2) sqrt(10 W) / sigma at tau after onset (W = short_s), and no test, even one told the
onset, passes a sqrt(10 tau³ / 3) / sigma: about 0.8 tau^1.5 for the ArduSub SITL drift. The sensors' noise, not
the test, bounds its delay (3-4 s at z = 5).

Gates do not reset it (a mode change does not move the water column), but the window starts afresh at the surface,
where a sensor may be out of the water.
"""

import math
from collections import deque
from dataclasses import dataclass

from aura.common.schemas import DepthsApart, Telemetry
from aura.services.detector.hold import fresh_values

RHO_G = 1000.0 * 9.80665  # Pa per metre of fresh water; sea water's is 2.5% more, well within the tolerance
READINGS = ("pressure", "pressure2", "depth")


@dataclass(frozen=True)
class DepthsSettings:
    short_s: float = 2.0
    baseline_s: float = 30.0
    min_baseline: int = 100  # samples in the baseline (10 s at 10 Hz)
    min_now: int = 10  # samples in the last short_s
    floor_pa: float = 10.0  # the difference's spread per sample is at least this (0.1 hPa, a millimetre of water)
    slope_tolerance: float = 0.25  # a water sensor's pressure per metre of depth within this share of RHO_G
    min_span_m: float = 1.0  # depths the regression must have spanned before it decides
    min_judged: int = 50  # samples it must have seen
    surface_depth: float = 0.3  # shallower than this (m) the window starts afresh


class _Regression:
    """Each sensor's pressure on the reported depth, by running sums about the first sample (for precision)."""

    def __init__(self) -> None:
        self.origin: tuple[float, float, float] | None = None
        self.n = 0
        self.sd = self.sdd = self.s1 = self.s1d = self.s2 = self.s2d = 0.0
        self.low, self.high = math.inf, -math.inf

    def add(self, p1: float, p2: float, depth: float) -> None:
        if self.origin is None:
            self.origin = (p1, p2, depth)
        o1, o2, od = self.origin
        a, b, d = p1 - o1, p2 - o2, depth - od
        self.n += 1
        self.sd += d
        self.sdd += d * d
        self.s1 += a
        self.s1d += a * d
        self.s2 += b
        self.s2d += b * d
        self.low, self.high = min(self.low, depth), max(self.high, depth)

    def slopes(self) -> tuple[float, float] | None:
        """Each sensor's Pa per metre of depth, None while the depth has not moved."""
        var = self.n * self.sdd - self.sd**2
        if self.n < 2 or var <= 0.0:
            return None
        return ((self.n * self.s1d - self.sd * self.s1) / var, (self.n * self.s2d - self.sd * self.s2) / var)

    @property
    def span(self) -> float:
        return self.high - self.low if self.n else 0.0


class _Span:
    """Running sums over a span of the window's rows (t, pressure, pressure2, depth), about an origin (for
    precision): what the means and the difference's spread need, at a constant cost a sample."""

    def __init__(self) -> None:
        self.rows: deque[tuple[float, float, float, float]] = deque()
        self.sums = [0.0] * 5  # pressure, pressure2, depth, their difference, its square

    def add(self, row: tuple[float, float, float, float], sign: float = 1.0) -> None:
        _, a, b, d = row
        for i, x in enumerate((a, b, d, a - b, (a - b) ** 2)):
            self.sums[i] += sign * x

    def push(self, row: tuple[float, float, float, float]) -> None:
        self.rows.append(row)
        self.add(row)

    def pop(self) -> tuple[float, float, float, float]:
        row = self.rows.popleft()
        self.add(row, -1.0)
        return row

    def mean(self, i: int) -> float:
        return self.sums[i] / len(self.rows)


class DepthsTest:
    """`update(real)` on every sample: the difference's step once the vehicle shows two water sensors, else None."""

    def __init__(self, settings: DepthsSettings = DepthsSettings(), max_age_s: float = 1.0) -> None:
        self.settings = settings
        self.max_age_s = max_age_s
        self.restart()

    def restart(self) -> None:
        """Forget the judgment and the window (the vehicle rebooted)."""
        self._regression = _Regression()
        self.water: tuple[float, float, float] | None = None  # both sensors' Pa/m and the span, once decided
        self.reset()

    def reset(self) -> None:
        """Start the window afresh."""
        self._base, self._now = _Span(), _Span()
        self._origin: tuple[float, float, float] | None = None

    def judged(self) -> tuple[float, float, float] | None:
        """What the judgment has seen so far: each sensor's Pa per metre of depth and the depths spanned (m)."""
        slopes = self._regression.slopes()
        return None if slopes is None else (*slopes, self._regression.span)

    def _judge(self, p1: float, p2: float, depth: float) -> None:
        s = self.settings
        reg = self._regression
        reg.add(p1, p2, depth)
        slopes = reg.slopes()
        if reg.n < s.min_judged or reg.span < s.min_span_m or slopes is None:
            return
        if all(abs(k / RHO_G - 1.0) <= s.slope_tolerance for k in slopes):
            self.water = (*slopes, reg.span)

    def update(self, real: Telemetry) -> DepthsApart | None:
        s = self.settings
        values = fresh_values(real, READINGS, self.max_age_s)
        if values is None:
            return None
        p1, p2, depth = values
        if self.water is None:
            self._judge(p1, p2, depth)
            if self.water is None:
                return None
        if depth < s.surface_depth:
            self.reset()
            return None
        t = real.t
        if self._origin is None:
            self._origin = (p1, p2, depth)
        o1, o2, od = self._origin
        base, now = self._base, self._now
        now.push((t, p1 - o1, p2 - o2, depth - od))
        split = t - s.short_s
        while now.rows and now.rows[0][0] <= split:
            base.push(now.pop())
        while base.rows and base.rows[0][0] < split - s.baseline_s:
            base.pop()
        n_base, n_now = len(base.rows), len(now.rows)
        if n_base < s.min_baseline or n_now < s.min_now:
            return None
        mean_base = base.mean(3)
        spread = max(s.floor_pa, math.sqrt(max(0.0, base.mean(4) - mean_base**2)))
        z = (now.mean(3) - mean_base) / (spread * math.sqrt(1.0 / n_now + 1.0 / n_base))
        k1, k2, span = self.water
        return DepthsApart(
            first_before=base.mean(0) + o1, first_now=now.mean(0) + o1,
            second_before=base.mean(1) + o2, second_now=now.mean(1) + o2,
            z=z, spread=spread, depth_before=base.mean(2) + od, depth_now=now.mean(2) + od,
            first_per_m=k1, second_per_m=k2, span_m=span,
        )  # fmt: skip


def departures(apart: DepthsApart) -> dict[str, float]:
    """Each sensor's share of the parting: how far its pressure moved from what the reported depth's change asks of
    it at its own Pa per metre, squared and normalised (the autopilot's own sensor follows the reported depth)."""
    change = apart.depth_now - apart.depth_before
    off = {"pressure": (apart.first_now - apart.first_before - apart.first_per_m * change) ** 2,
           "pressure2": (apart.second_now - apart.second_before - apart.second_per_m * change) ** 2}
    total = sum(off.values())
    return {k: v / total for k, v in off.items()} if total > 0.0 else {"pressure": 0.5, "pressure2": 0.5}
