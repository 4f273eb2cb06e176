"""What a signature entry says in numbers: its deviation in SI units, whether it is worth stating, its share
of MD², and the held-stick output changes both the facts and the cues read."""

import math
import statistics
from collections.abc import Sequence

from aura.common.channels import CHANNELS
from aura.common.schemas import Anomaly, HeldVelocity, SignatureEntry, Telemetry

# What counts as a deviation worth stating, per MAVLink unit of a signature entry.
FLOORS: dict[str, float] = {"deg": 3.0, "us": 20.0, "mm": 100.0, "cm/s": 10.0, "m/s": 0.1, "rad": 0.05,
                            "rad/s": 0.05, "mV": 300.0, "cA": 30.0}
# A deviation of this size in each unit weighs one when the payload carries no shares of MD².
SCALES: dict[str, float] = {"deg": 10.0, "us": 100.0, "mm": 300.0, "cm/s": 20.0, "m/s": 0.2, "rad": 0.1,
                            "rad/s": 0.1, "mV": 500.0, "cA": 100.0}


def si(entry: SignatureEntry) -> float:
    """The entry's deviation in SI units (depth positive down, climb positive up)."""
    ch = CHANNELS.get(entry.channel)
    if ch is None or ch.to_mavlink == 0.0:
        return entry.deviation
    return entry.deviation / ch.to_mavlink


def significant(entry: SignatureEntry, anomaly: Anomaly | None = None, share: float = 0.15) -> bool:
    """Worth stating: above its unit's floor, or carrying a fair share of MD²."""
    if not all(math.isfinite(v) for v in (entry.expected, entry.observed, entry.deviation)):
        return False
    if anomaly is not None and anomaly.contributions.get(entry.channel, 0.0) >= share:
        return True
    return abs(entry.deviation) >= FLOORS.get(entry.unit, 0.0) and entry.deviation != 0.0



def ordered_signature(anomaly: Anomaly) -> list[SignatureEntry]:
    """The significant entries, the largest share of MD² (then the largest relative deviation) first."""
    entries = [e for e in anomaly.signature if significant(e, anomaly)]

    def weight(e: SignatureEntry) -> tuple[float, float]:
        return (anomaly.contributions.get(e.channel, 0.0), abs(e.deviation) / SCALES.get(e.unit, 1.0))

    return sorted(entries, key=weight, reverse=True)



DRAW_CHANNEL = "battery_current"  # the detector's entry: the current since onset against the T200 table's


def shares(anomaly: Anomaly) -> dict[str, float]:
    """Each channel's share of MD²: the payload's own, else the scaled squared deviations. Thruster outputs the
    twin did not predict (a twin driven by them) join with the part they would have had as residuals of their own."""
    finite = {k: v for k, v in anomaly.contributions.items() if math.isfinite(v) and v > 0.0}
    total = sum(finite.values())
    if total > 0.0:
        own = {k: v / total for k, v in finite.items()}
        extra = unpredicted_outputs(anomaly)
        if not extra or not math.isfinite(anomaly.md2) or anomaly.md2 <= 0.0:
            return own
        whole = anomaly.md2 + sum(extra.values())
        return {**{k: v * anomaly.md2 / whole for k, v in own.items()}, **{k: v / whole for k, v in extra.items()}}
    raw = {e.channel: (e.deviation / SCALES.get(e.unit, 1.0)) ** 2 for e in anomaly.signature
           if math.isfinite(e.deviation) and significant(e) and e.channel != DRAW_CHANNEL}
    total = sum(raw.values())
    return {k: v / total for k, v in raw.items()} if total > 0.0 else {}


# The outputs' level before onset is read this long before it and earlier (the detector's draw baseline does
# the same): a fault that began a little before the estimated onset must not enter it.
BEFORE_ONSET_GAP_S = 1.0


def unpredicted_outputs(anomaly: Anomaly) -> dict[str, float]:
    """Each significant thruster output's move from its level before onset, squared in units of its own wander then
    (never finer than SERVO_OUTPUT_RAW's 1 µs), for the outputs the twin does not predict: what a residual of
    its own would add to MD². A real autopilot's answer to a fault it compensates shows there, and nowhere else."""
    twin = anomaly.window_twin[-1] if anomaly.window_twin else None
    if twin is None:
        return {}
    out = {}
    for e in anomaly.signature:
        if (not e.channel.startswith("servo") or e.channel in anomaly.contributions or twin.get(e.channel) is not None
                or not significant(e)):
            continue
        before = [v for tm in anomaly.window_real if tm.t < anomaly.onset_t - BEFORE_ONSET_GAP_S
                  and (v := tm.get(e.channel)) is not None and math.isfinite(v)]
        if len(before) >= 2:
            out[e.channel] = (si(e) / max(statistics.pstdev(before), OUTPUT_RESOLUTION_US)) ** 2
    return out


def median_reading(samples: Sequence[Telemetry], name: str) -> float | None:
    """The median of a channel's finite readings over the samples, or None where it has none."""
    values = [v for tm in samples if (v := tm.get(name)) is not None and math.isfinite(v)]
    return statistics.median(values) if values else None


def clamp(x: float) -> float:
    return 0.0 if not math.isfinite(x) else min(1.0, max(0.0, x))


def cosine(u: Sequence[float], v: Sequence[float]) -> float:
    """The cosine of two vectors, in [0, 1] (opposed ones 0); 0 where either is all zeros."""
    nu, nv = math.sqrt(sum(x * x for x in u)), math.sqrt(sum(x * x for x in v))
    return clamp(sum(x * y for x, y in zip(u, v, strict=True)) / (nu * nv)) if nu > 0.0 and nv > 0.0 else 0.0


def ramp(x: float, bounds: tuple[float, float]) -> float:
    """0 up to bounds[0], rising linearly to 1 at bounds[1] (falling, where bounds[1] is the smaller)."""
    return clamp((x - bounds[0]) / (bounds[1] - bounds[0]))


# Under held sticks the horizontal outputs of a healthy vehicle wander by a few µs (their 1 s mean by about
# 2 µs); the heading controller answering a new turning moment moves them by tens.
HELD_OUTPUTS_US = (5.0, 10.0)  # RMS change at which the cue starts and saturates
# A real autopilot's outputs may be far quieter (ArduSub SITL in a held turn: its answer to a dead thruster is
# 6 µs on every horizontal output, against 1.4 µs of wander over the baseline), so the change also counts in units of
# the outputs' own wander over the baseline, never finer than SERVO_OUTPUT_RAW's 1 µs: at the simulator's
# wander of 2.5 µs these bounds are the ones above.
HELD_OUTPUTS_WANDER = (2.0, 4.0)
OUTPUT_RESOLUTION_US = 1.0


def output_steps(held: HeldVelocity) -> dict[str, float]:
    """Each horizontal output's change (µs) while the sticks were held, for the outputs reported both times."""
    return {n: held.outputs_now[n] - held.outputs_before[n] for n in held.outputs_now if n in held.outputs_before}


def held_outputs(held: HeldVelocity) -> float:
    """How much the horizontal outputs changed while the sticks were held (the RMS over the thrusters)."""
    steps = output_steps(held)
    if not steps:
        return 0.0
    rms = math.sqrt(sum(d * d for d in steps.values()) / len(steps))
    absolute = ramp(rms, HELD_OUTPUTS_US)
    spread = held.outputs_spread
    if not all(math.isfinite(spread.get(n, math.nan)) for n in steps):
        return absolute
    wander = math.sqrt(sum((d / max(spread[n], OUTPUT_RESOLUTION_US)) ** 2 for n, d in steps.items()) / len(steps))
    return max(absolute, ramp(wander, HELD_OUTPUTS_WANDER))
