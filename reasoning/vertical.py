"""Whether the vehicle moved against its vertical outputs' step or not: a weight they hold it against, or a depth
reading they follow.

A weight change and a drifting depth sensor both step the vertical outputs under held sticks. A vehicle grown
heavier (or lighter) sinks (rises) first, and the depth controller's step answers that motion: the vehicle's own
vertical velocity parts from the twin's against the way the outputs now push. A drifting reading moves no vehicle:
the controller follows the number, the vehicle goes the way the outputs push it (or, where the vertical velocity is
read from the same sensor, not at all), never against them. The velocity is GLOBAL_POSITION_INT's (`vd`), not
VFR_HUD's climb, which is the pressure sensor's own rate and carries the drift.

Measured on the detector's anomalies of both faults over the five pilot profiles (EVALUATION.md, "Telling a depth
drift from a weight change"): a weight change moves the vehicle 0.03-0.2 m/s against its outputs' step, a depth
drift raised by the outputs test at most 0.014 m/s.
"""

import math
import statistics

from aura.common.schemas import Anomaly
from aura.reasoning.signature import BEFORE_ONSET_GAP_S, ramp

# m/s of vertical velocity against the outputs' push (relative to the twin's) at which it starts and fully counts.
AGAINST_MS = (0.015, 0.03)


def climb_departure(anomaly: Anomaly) -> float | None:
    """How much the vehicle's climb (from `vd`, up positive) parted from the twin's since before onset (m/s): the
    mean from onset on less the mean before it (before the gap the outputs' level is read over, where it has
    samples); None when the windows do not hold enough of them."""
    twin = {tm.t: tm.get("vd") for tm in anomaly.window_twin}
    before: list[float] = []
    early: list[float] = []
    after: list[float] = []
    for tm in anomaly.window_real:
        real, other = tm.get("vd"), twin.get(tm.t)
        if real is None or other is None or not (math.isfinite(real) and math.isfinite(other)):
            continue
        up = other - real  # vd is down-positive
        if tm.t >= anomaly.onset_t:
            after.append(up)
        elif tm.t < anomaly.onset_t - BEFORE_ONSET_GAP_S:
            early.append(up)
        else:
            before.append(up)
    reference = early if len(early) >= 2 else early + before
    if not after or len(reference) < 2:
        return None
    return statistics.fmean(after) - statistics.fmean(reference)


def lift_against(anomaly: Anomaly, lift: float, size: float) -> tuple[float, float]:
    """(against, unopposed) for vertical outputs whose mean push departs by `lift` µs (up positive, as the `lift_up`
    cue reads it), which counts `size` in [0, 1] (the lift cues' own). Against: the vehicle's climb parted from the
    twin's the other way than the outputs push, as a weight moves it. Unopposed: the outputs pushed and the vehicle
    did not move against them. Both scaled by `size`; 0, 0 without the windows."""
    climb = climb_departure(anomaly)
    if climb is None or size <= 0.0:
        return 0.0, 0.0
    against = ramp(-math.copysign(1.0, lift) * climb, AGAINST_MS)
    return size * against, size * (1.0 - against)
