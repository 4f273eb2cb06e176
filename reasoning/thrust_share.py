"""Whether a thruster pushes against its own output: a thruster wired or fitted the wrong way round, told from a
dead or weak one and from a pull from outside by what the vehicle's gyro and battery current show.

A vertical thruster reversed. On a frame with two vertical thrusters abeam (the BlueROV2's), the mixer asks roll of
them as a difference (one up by r, the other down by r) and lift as their sum. With one of them pushing the other
way, the roll moment they give is twice the lift asked of them and no longer depends on the roll asked at all, while
the roll the controller asks comes out as lift: the stabiliser has lost its hold on the roll. So the roll rate, once
it departs, keeps building sample after sample whatever the outputs answer. Every other cause the taxonomy knows
leaves the controller its hold: a dead or weak thruster takes away at most its own (bounded) moment, a shifted
payload or a tether puts a fixed moment on the hull, and the answer slows the rate within a few samples of
onset (measured on the development seasons: EVALUATION.md, helper `thrust`).

A horizontal thruster reversed pushes with twice its thrust against the way its output asks while it turns and draws
its full current: the yaw kick is beyond what losing that thruster gives, and the battery lacks none of its draw.
The push lies along that thruster's line (in direction, as the mixer's factors give it). A dead or weak thruster's kick
stays within its loss and its draw goes missing; a pull from outside does not scale with the outputs and may come
from any side (and at rest, where no output works, this cue stays silent).

Read on the vehicle's own telemetry only: ATTITUDE's rates (the gyro), SERVO_OUTPUT_RAW, SYS_STATUS's current, and
the twin's rates only as the reference the departure is taken from.
"""

import math
import statistics

from aura.common.channels import HORIZONTAL_SERVOS, HORIZONTAL_YAW
from aura.common.schemas import Anomaly
from aura.common.vehicle.mixer import PWM_NEUTRAL, PWM_RANGE
from aura.reasoning.lost_thrust import BEFORE_S, missing_draw, pitches
from aura.reasoning.signature import ramp
from aura.reasoning.thrust import HORIZONTAL_AXES, along_thruster, departure

# Samples from this long before the detector's onset count as after it (the fault starts up to 0.3 s before).
SINCE_S = 0.25
# The rate's departure (rad/s) at which a build-up starts to count and counts fully: well above a healthy vehicle's
# wander from the twin (about 0.01 rad/s a sample).
RUNAWAY_RATE = (0.06, 0.12)
# The rate's growth over each of the last two sample steps (rad/s) at which it starts and fully counts as building:
# a healthy answer slows it to nothing within a few samples of a step.
RUNAWAY_GROWTH = (0.0, 0.02)
# The last step's growth as a share of the step before: below the first it slows (an answered moment), from the
# second it builds at least as fast.
RUNAWAY_KEEPS = (0.6, 0.9)
RUNAWAY_SPANS = (1, 2)  # the sample steps (of 0.1 s) over which the build-up is read
# The last sample's growth as a share of the step's mean growth per sample, below which the build-up has stopped: the
# seasons' shifted payloads 0.13 (their roll steps over two samples, then holds), reversed thrusters 0.67-1.7.
RUNAWAY_STILL = (0.2, 0.5)
# The yaw rate's step (rad/s) beside the roll up to which the roll is the only axis moving, and from which it is not.
NO_YAW_KICK = (0.3, 0.1)
# The yaw kick per unit of the busiest horizontal output (rad/s): losing one thruster gives up to about 0.6-1.0
# (clues.YAW_KICK_PER_OUTPUT; measured on the development seasons 0.4-0.8 when raised), one pushing the other way
# 1.4-2.3.
YAW_BEYOND_PER_OUTPUT = (1.0, 1.3)
# The surge and sway departure (m/s) at which its direction counts, and its surge-to-sway ratio against the thruster
# line's (the smaller of the two ratios) from which it lies along that line: the seasons' thrusters pushing the other
# way 0.6-1.1, a tether pulling abeam 0.25.
LINE_MS = (0.1, 0.2)
LINE_RATIO = (0.35, 0.5)
BUSY_OUTPUT = (0.15, 0.3)  # the busiest horizontal output (of full range) at which the kick says anything
# The battery's missing share of the busiest thruster's draw (lost_thrust.missing_draw) at which a thruster no longer
# draws all it asks (the first) and still does (the second, and below); and the busiest draw, in spreads of the missing
# current, at which that share is sure.
DRAW_KEPT = (0.5, 0.3)
DRAW_SURE = (3.0, 6.0)


def rate_departures(anomaly: Anomaly, name: str) -> list[float]:
    """The rate's departure from the twin's (rad/s) less its level before onset, at each sample from just before onset
    on; where the twin re-anchored in between (set to the vehicle's state, it steps of itself), the vehicle's own rate
    less its own level. Empty without the samples."""
    twin = {tm.t: tm for tm in anomaly.window_twin}
    anchoring = 0
    series: list[tuple[float, int, float, float]] = []
    for tm in anomaly.window_real:
        other = twin.get(tm.t)
        if other is None:
            continue
        anchoring += other.reanchored
        a, b = tm.get(name), other.get(name)
        if a is not None and b is not None and math.isfinite(a) and math.isfinite(b):
            series.append((tm.t, anchoring, a, a - b))
    since = next((k for t, k, _, _ in series if t >= anomaly.onset_t - SINCE_S), None)
    level = [(k, a, d) for t, k, a, d in series if anomaly.onset_t - BEFORE_S[0] <= t < anomaly.onset_t - BEFORE_S[1]]
    if since is None or not level:
        return []
    after = [(k, a, d) for t, k, a, d in series if t >= anomaly.onset_t - SINCE_S]
    apart = [d for k, _, d in level if k == since]
    if apart and all(k == since for k, _, _ in after):
        base = statistics.median(apart)
        return [d - base for _, _, d in after]
    own = statistics.median(a for _, a, _ in level)
    return [a - own for _, a, _ in after]


def runaway(departures: list[float]) -> float:
    """How surely a rate's departure is still building at the window's end, at least as fast as a step before: 0 for
    one that steps and is slowed (or too few samples). Read over steps of one sample and of two (the rate's samples
    jitter by about 0.01 rad/s, so a roll that builds steadily may stall for one sample and jump the next)."""
    return max((_building(departures[-1 - 2 * span::span], span, departures[-2]) for span in RUNAWAY_SPANS
                if len(departures) > 2 * span), default=0.0)


def _building(three: list[float], span: int, last: float) -> float:
    """`runaway` over three departures ``span`` samples apart, ``last`` the departure one sample before the end."""
    a, b, c = three
    sense = math.copysign(1.0, c)
    g1, g2 = sense * (b - a), sense * (c - b)
    size = ramp(abs(c), RUNAWAY_RATE)
    growing = ramp(min(g1, g2) / span, RUNAWAY_GROWTH)
    keeps = ramp(g2 / g1, RUNAWAY_KEEPS) if g1 > 0.0 else 0.0
    # ... and still over the last sample: a shifted payload's roll steps over two samples, then stops
    still = ramp(sense * (c - last) * span / g2, RUNAWAY_STILL) if g2 > 0.0 else 0.0
    return size * growing * keeps * still


def attitude_runaway(anomaly: Anomaly) -> float:
    """The roll (or pitch) rate kept building against the stabiliser through the window with no yaw kick beside it, as
    when a vertical thruster pushes the other way; 0 where it was slowed or barely moved. A vertical thruster has no
    yaw arm; a tether's pull leaves the hull off its axis at the rear and turns it as it rolls it."""
    # Only the axes the vertical thrusters hold: on a frame whose vertical thrusters sit abeam (the BlueROV2's) no
    # thruster holds the pitch, and a pitch moment (a shifted payload's) builds its rate whatever the cause.
    axes = ("roll_rate", "pitch_rate") if pitches(anomaly.frame) else ("roll_rate",)
    building = max((runaway(rate_departures(anomaly, n)) for n in axes), default=0.0)
    yaw = rate_departures(anomaly, "yaw_rate")
    return building * ramp(max((abs(d) for d in yaw), default=0.0), NO_YAW_KICK)


def yaw_beyond_loss(anomaly: Anomaly) -> float:
    """The yaw kick was beyond what losing the busiest horizontal thruster gives while the battery drew all that the
    outputs ask, as a horizontal thruster pushing the other way gives; 0 at rest or without the samples."""
    yaw = rate_departures(anomaly, "yaw_rate")
    found = missing_draw(anomaly)
    before = [tm for tm in anomaly.window_real if tm.t < anomaly.onset_t - BEFORE_S[1]]
    if not yaw or found is None or not before:
        return 0.0
    outputs = [v for n in HORIZONTAL_SERVOS if (v := before[-1].get(n)) is not None and math.isfinite(v)]
    now = [v for n in HORIZONTAL_SERVOS if (v := anomaly.window_real[-1].get(n)) is not None and math.isfinite(v)]
    if len(outputs) != len(HORIZONTAL_SERVOS) or len(now) != len(outputs):
        return 0.0
    # Only where the heading controller resists the yaw: where it drives it (chasing a heading it reads wrong) the
    # kick is its own and says nothing of a thruster.
    demand = sum(y * (b - a) for y, a, b in zip(HORIZONTAL_YAW, outputs, now, strict=True))
    if demand * yaw[-1] >= 0.0:
        return 0.0
    output = max(abs(v - PWM_NEUTRAL) / PWM_RANGE for v in outputs)
    kick = max(abs(d) for d in yaw)
    missing, busiest, spread = found
    kept = ramp(missing / max(busiest, 1e-3), DRAW_KEPT) * ramp(busiest / spread, DRAW_SURE)
    return ramp(output, BUSY_OUTPUT) * ramp(kick / max(output, 1e-3), YAW_BEYOND_PER_OUTPUT) * kept * on_a_line(anomaly)


def on_a_line(anomaly: Anomaly) -> float:
    """How well the vehicle's surge and sway departure lies along one horizontal thruster's line (its direction, not
    only its signs: a pull from outside may come from any side), 0 where it barely moved."""
    d = departure(anomaly)
    thruster = along_thruster(d) if d is not None else None
    if d is None or thruster is None:
        return 0.0
    du, dv = abs(d[0]), abs(d[1])
    forward, lateral = (abs(f) for f in HORIZONTAL_AXES[thruster][:2])
    if min(du, dv, forward, lateral) <= 0.0:
        return 0.0
    ratio = (du / dv) / (forward / lateral)
    return ramp(math.hypot(du, dv), LINE_MS) * ramp(min(ratio, 1.0 / ratio), LINE_RATIO)


def thrust_reversed(anomaly: Anomaly) -> float:
    """A thruster pushes against its output, vertical or horizontal: one cue whichever thruster it is, so that the
    cases of the cause agree across thrusters and profiles (each on another thruster, they share this and little
    else)."""
    return max(attitude_runaway(anomaly), yaw_beyond_loss(anomaly))
