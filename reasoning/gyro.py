"""Whether the reported heading turned as the gyro says the vehicle turned.

The yaw rate is the gyro's; the heading is the estimator's, which a compass pulls. A heading that moves without the
rate (a compass bias steps in) or stays while the rate says the vehicle turns (a stabilised vehicle turned by its
heading hold chasing a bent compass, the estimate following the compass) is a heading source gone wrong: no force
on the vehicle parts the two, as its heading and its rate move together whatever pushes it.
"""

import itertools
import math

from aura.common.schemas import Anomaly, Telemetry
from aura.reasoning.signature import ramp

# Heading minus the yaw rate's integral over the window (rad) at which the cue starts and counts fully: beyond what
# integrating a 10 Hz window of a turning vehicle's rate misses (a step of 0.9 rad/s costs 0.05 rad at most).
APART_RAD = (0.06, 0.15)


def _heading_rate(tm: Telemetry) -> float | None:
    """The heading's rate the body rates give, (q sin(roll) + r cos(roll)) / cos(pitch), or the yaw rate alone
    where the sample lacks the attitude (the same within 2% at 10 degrees of roll and pitch)."""
    values = tm.values
    r, roll, pitch, q = (values.get(k) for k in ("yaw_rate", "roll", "pitch", "pitch_rate"))
    if r is None:
        return None
    if roll is None or pitch is None or q is None or (cos_pitch := math.cos(pitch.value)) < 0.1:
        return r.value
    return (q.value * math.sin(roll.value) + r.value * math.cos(roll.value)) / cos_pitch


def heading_apart(anomaly: Anomaly) -> float | None:
    """The window's change of the reported heading less the integral of its yaw rate (rad), None without both."""
    samples = [(tm.t, y, r) for tm in anomaly.window_real if (y := tm.get("yaw")) is not None
               and (r := _heading_rate(tm)) is not None and math.isfinite(y) and math.isfinite(r)]
    if len(samples) < 2:
        return None
    turned = integral = 0.0
    for (t0, y0, r0), (t1, y1, r1) in itertools.pairwise(samples):
        turned += math.remainder(y1 - y0, math.tau)
        integral += 0.5 * (r0 + r1) * (t1 - t0)
    return turned - integral


def heading_off_gyro(anomaly: Anomaly) -> float:
    """0 where the heading moved as the gyro's rate, rising to 1 where the two parted by `APART_RAD`[1] or more."""
    apart = heading_apart(anomaly)
    if apart is None:
        return 0.0
    return ramp(abs(apart), APART_RAD)
