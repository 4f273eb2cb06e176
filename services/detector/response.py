"""The response test: under one held stick, the vehicle must answer it as much as its twin does for the same outputs.

A twin driven by the vehicle's own SERVO_OUTPUT_RAW gets the autopilot's answer to a fault along with everything else:
in a steady turn with a thruster dead, ArduSub's yaw-rate loop raises the other three outputs a little, the twin flies
on those outputs with four thrusters and turns faster than the vehicle does. The residual test sees that difference
(yaw rate 0.05 rad/s) inside one `manoeuvre` regime that also holds forward transits, whose yaw-rate residual spreads
0.15-0.2 rad/s; in a pure turn it spreads 0.01 (EVALUATION.md). Line or weed caught on the frame is the same story on
any axis: slower for the same outputs.

So, for each axis a stick commands alone (every other stick within the deadband of neutral), past `settle_s` of the
stick held: the axis's residual (real less twin: yaw rate, surge, climb) less what this vehicle's twin is known to
get wrong in proportion to its own answer (`gain`, learnt in commissioning: a fitted twin turns a few per cent
slower or faster than its vehicle, the same in every turn), as a shortfall against the twin's answer, averaged over
`window_s`, in units of that mean's spread in the commissioning logs (`sigma`). A vehicle that answers less than its
twin says (a thruster lost, drag added) drives it up; one that answers more is a push from outside, the other tests'.

Its statistics come from commissioning (`fit_responses`: the logs' own pairs), in the model file; a model without
them leaves the test silent.
"""

import math
from collections import deque
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import msgspec
import numpy as np
import numpy.typing as npt

from aura.common.schemas import Telemetry
from aura.services.detector.hold import fresh_values

# Each axis: its stick (RC channel name) and the residual channel(s) that carry its answer. The surge is the
# north/east velocity turned to the body frame at the real heading.
AXES: dict[str, tuple[str, tuple[str, ...]]] = {
    "yaw": ("pilot_yaw", ("yaw_rate",)),
    "forward": ("pilot_forward", ("vn", "ve")),
    "throttle": ("pilot_throttle", ("climb",)),
}
TRANSLATION_STICKS = ("pilot_forward", "pilot_lateral", "pilot_throttle", "pilot_yaw")
NEUTRAL_US = 1500.0
Vector = Sequence[float] | npt.NDArray[np.float64]  # a residual vector over the model's channels


class ResponseStats(msgspec.Struct, kw_only=True, frozen=True):
    """One axis's answer against the twin's: residual = gain x the twin's answer + noise, whose `window_s` mean
    spreads `sigma` (the axis's unit: rad/s, m/s)."""

    gain: float
    sigma: float
    samples: int = 0  # the commissioning samples it was learnt on
    widened: float = 1.0  # sigma's factor from the held-out check


@dataclass(frozen=True)
class ResponseSettings:
    settle_s: float = 1.5  # after the stick's last change: the answer takes about this long to build
    # after the twin re-anchors: its climb then jumps to the vehicle's reported one and comes back over about 0.5 s
    anchor_s: float = 1.0
    window_s: float = 0.5
    min_answer: float = 0.1  # the twin's answer (rad/s, m/s) below which an axis says nothing
    deadband_us: float = 25.0  # a stick this close to neutral is not commanding
    min_samples: int = 4  # in the window


@dataclass(frozen=True)
class ResponseStep:
    """The held axis's shortfall: z (in units of sigma), and the real and twin answers over the window."""

    axis: str
    z: float
    real: float
    twin: float
    expected: float  # the real answer the twin and the vehicle's known gain predict

    def contributions(self) -> dict[str, float]:
        return dict.fromkeys(AXES[self.axis][1], 1.0 / len(AXES[self.axis][1]))


def held_axis(real: Telemetry, deadband_us: float, max_age_s: float) -> str | None:
    """The one axis of AXES whose stick is off neutral while every other translation or yaw stick is within the
    deadband; None otherwise (no stick, several, or the pilot's channels unknown)."""
    sticks = fresh_values(real, TRANSLATION_STICKS, max_age_s)
    if sticks is None:
        return None
    off = [name for name, v in zip(TRANSLATION_STICKS, sticks, strict=True) if abs(v - NEUTRAL_US) > deadband_us]
    if len(off) != 1:
        return None
    return next((axis for axis, (stick, _) in AXES.items() if stick == off[0]), None)


def answer(axis: str, channels: Sequence[str], r: Vector, real: Telemetry, twin: Telemetry, *,
           max_age_s: float) -> tuple[float, float] | None:
    """(the residual on the axis, the twin's answer), or None when a reading is missing."""
    names = AXES[axis][1]
    try:
        idx = [channels.index(n) for n in names]
    except ValueError:
        return None
    res = [r[i] for i in idx]
    if not all(math.isfinite(x) for x in res):
        return None
    if axis != "forward":
        got = fresh_values(twin, names, max_age_s)
        return (res[0], got[0]) if got is not None else None
    yaw = fresh_values(real, ("yaw",), max_age_s)
    own = fresh_values(twin, ("vn", "ve", "yaw"), max_age_s)
    if yaw is None or own is None:
        return None
    c, s = math.cos(yaw[0]), math.sin(yaw[0])
    return c * res[0] + s * res[1], math.cos(own[2]) * own[0] + math.sin(own[2]) * own[1]


class ResponseTest:
    def __init__(self, stats: dict[str, ResponseStats], channels: Sequence[str],
                 settings: ResponseSettings = ResponseSettings(), max_age_s: float = 1.0) -> None:
        self.stats = {a: s for a, s in stats.items() if a in AXES and s.sigma > 0.0}
        self.channels = list(channels)
        self.settings = settings
        self.max_age_s = max_age_s
        self._anchor = -math.inf
        self.reset()

    def reset(self) -> None:
        """Forget the window (a gate, a stick change, a clock jump)."""
        self._rows: deque[tuple[float, float, float, float]] = deque()  # t, shortfall, real, twin answer
        self._key: tuple[str, float] | None = None
        self._sum = 0.0

    def reanchored(self, t: float) -> None:
        """The twin took the real state at `t`: its answer is the vehicle's for a while, not its own."""
        self._anchor = t
        self.reset()

    def update(self, real: Telemetry, twin: Telemetry, r: Vector, held_since: float | None
               ) -> ResponseStep | None:
        """This sample's step, or None while no single axis has been held past settling (or its answer is small)."""
        s = self.settings
        axis = held_axis(real, s.deadband_us, self.max_age_s) if self.stats else None
        if (axis is None or axis not in self.stats or held_since is None or real.t - held_since < s.settle_s
                or real.t - self._anchor < s.anchor_s):
            self.reset()
            return None
        if self._key != (axis, held_since):
            self.reset()
            self._key = (axis, held_since)
        got = answer(axis, self.channels, r, real, twin, max_age_s=self.max_age_s)
        if got is None or abs(got[1]) < s.min_answer:
            self.reset()
            self._key = (axis, held_since)
            return None
        stats = self.stats[axis]
        res, own = got
        sign = 1.0 if own > 0.0 else -1.0
        shortfall = -sign * (res - stats.gain * own)
        rows = self._rows
        rows.append((real.t, shortfall, own + res, own))
        self._sum += shortfall
        while rows[0][0] <= real.t - s.window_s:
            self._sum -= rows.popleft()[1]
        if len(rows) < s.min_samples:
            return None
        n = len(rows)
        real_mean = sum(x[2] for x in rows) / n
        twin_mean = sum(x[3] for x in rows) / n
        return ResponseStep(axis=axis, z=self._sum / n / stats.sigma, real=real_mean, twin=twin_mean,
                            expected=twin_mean * (1.0 + stats.gain))


def shortfalls(stats: dict[str, ResponseStats], channels: Sequence[str],
               runs: Iterable[Iterable[tuple[Telemetry, Telemetry, Sequence[float], float | None]]],
               settings: ResponseSettings = ResponseSettings(), max_age_s: float = 1.0) -> list[float]:
    """The test's z on every sample of `runs` (each a sequence of (real, twin, residual, held_since)) where it
    says something: what commissioning checks on the logs' held-out part."""
    out = []
    for run in runs:
        test = ResponseTest(stats, channels, settings, max_age_s)
        for real, twin, r, held in run:
            if twin.reanchored:
                test.reanchored(real.t)
                continue
            step = test.update(real, twin, r, held)
            if step is not None:
                out.append(step.z)
    return out


def fit_responses(channels: Sequence[str],
                  runs: Sequence[Sequence[tuple[Telemetry, Telemetry, Sequence[float], float | None]]],
                  settings: ResponseSettings = ResponseSettings(), max_age_s: float = 1.0,
                  min_samples: int = 150) -> dict[str, ResponseStats]:
    """Each axis's gain and window spread from nominal runs: gain by least squares of the residual on the twin's
    answer (through the origin), sigma the spread of the window means of what is left. An axis with fewer than
    `min_samples` held samples is left out: the test does not judge what commissioning did not see."""
    rows: dict[str, list[tuple[float, float]]] = {}
    for run in runs:
        anchor = -math.inf
        for real, twin, r, held in run:
            if twin.reanchored:
                anchor = real.t
            axis = held_axis(real, settings.deadband_us, max_age_s)
            if axis is None or held is None or real.t - held < settings.settle_s or real.t - anchor < settings.anchor_s:
                continue
            got = answer(axis, channels, r, real, twin, max_age_s=max_age_s)
            if got is not None and abs(got[1]) >= settings.min_answer:
                rows.setdefault(axis, []).append(got)
    out = {}
    for axis, seen in rows.items():
        if len(seen) < min_samples:
            continue
        gain = sum(x * y for x, y in seen) / sum(y * y for _, y in seen)
        zs = shortfalls({axis: ResponseStats(gain=gain, sigma=1.0)}, channels, runs, settings, max_age_s)
        if len(zs) < min_samples // 2:
            continue
        # about zero, not the mean: a shortfall the twin keeps in every turn is no fault, but it is in the spread
        out[axis] = ResponseStats(gain=gain, sigma=math.sqrt(sum(z * z for z in zs) / len(zs)), samples=len(seen))
    return out


Run = list[tuple[Telemetry, Telemetry, list[float], float | None]]


def response_runs(logs: Iterable[Iterable[tuple[Telemetry, Telemetry]]], channels: Sequence[str], *,
                  transient_s: float = 2.0, deadband_us: float = 25.0, max_age_s: float = 1.0) -> list[Run]:
    """Each log's (real, twin) pairs as the test sees them: with the residual vector and when the sticks last moved
    (a re-anchoring sample's residual is zero by construction: the test only notes when it came)."""
    from aura.services.detector.regimes import RegimeTracker
    from aura.services.detector.residuals import ResidualBuilder

    out = []
    for log in logs:
        builder = ResidualBuilder(channels, max_age_s)
        sticks = RegimeTracker(transient_s=transient_s, deadband_us=deadband_us, max_age_s=max_age_s)
        run: Run = []
        for real, twin in log:
            sticks.regime(real, twin)
            r = builder.build(real, twin)
            run.append((real, twin, r.tolist(), sticks.held_since))
        out.append(run)
    return out


def checked(stats: dict[str, ResponseStats], channels: Sequence[str], held_out: Sequence[Run], threshold: float, *,
            settings: ResponseSettings = ResponseSettings(), factors: Sequence[float] = (1.5, 2.0, 3.0, 4.0)
            ) -> dict[str, ResponseStats]:
    """Each axis's sigma widened until no window of the held-out logs passes `threshold` (a few minutes of logs
    understate the tails); an axis still over it at the largest factor is dropped."""
    out = {}
    for axis, s in stats.items():
        zs = shortfalls({axis: s}, channels, held_out, settings)
        worst = max(zs, default=0.0)
        if worst <= threshold:
            out[axis] = s
            continue
        factor = next((f for f in factors if worst / f <= threshold), None)
        if factor is not None:
            out[axis] = msgspec.structs.replace(s, sigma=s.sigma * factor, widened=factor)
    return out
