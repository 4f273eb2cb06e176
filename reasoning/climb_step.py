"""Whether the reported climb rate stepped, as a sensor's does, or built up, as a vehicle's speed does.

A vehicle's vertical speed can change only as fast as the forces on it accelerate its mass and the water it carries
along: a weight change of any size in the taxonomy's range builds the climb rate's departure from the twin's over
several samples (the simulated BlueROV2: 0.4-1.5 kg over 0.3-0.5 s, the largest single step at most about half of
the change). A depth reading that starts to drift moves the reported climb rate at once, by the drift's rate, and
leaves it there: nearly all of the change in one sample.

The reading is VFR_HUD's climb against the twin's, never GLOBAL_POSITION_INT's vertical speed (on a real ArduSub it
follows the depth estimate too). A step can only be a reading's; a build is weaker evidence against one, for a real
autopilot's estimator lags a drifting reading and its depth hold moves the vehicle (ArduSub SITL F6: 0.05 m/s of
drift builds in the climb over about 1.3 s, `built` 0.3-0.54), so the taxonomy weighs `built` lightly.
"""

import math
import statistics

from aura.common.schemas import Anomaly
from aura.reasoning.signature import ramp

# Seconds before onset over which the climb's departure is taken as its level before the change: a weight's ramp
# starts up to about 0.3 s before the detector's onset.
BEFORE_S = (1.5, 0.4)
# m/s of change in the climb's departure at which the cue starts and counts fully: the climb reading's noise is about
# 0.01-0.02 m/s a sample, and the smallest drift in the taxonomy is 0.05 m/s.
CHANGE_MS = (0.04, 0.07)
# The largest step between two samples as a share of the whole change at which the cue starts and counts fully.
STEP_SHARE = (0.6, 0.85)
# ... and at which a climb counts as built up, from none to fully.
BUILT_SHARE = (0.6, 0.45)
# Samples further apart than this (s) are no step: at a slow stream a vehicle's ramp fits between two samples.
MAX_GAP_S = 0.2


def _departures(anomaly: Anomaly) -> list[tuple[float, float]]:
    """(t, climb real - twin) over the window, each real sample against the twin's nearest in time."""
    twin = [(tm.t, v) for tm in anomaly.window_twin if (v := tm.get("climb")) is not None and math.isfinite(v)]
    if not twin:
        return []
    out: list[tuple[float, float]] = []
    for tm in anomaly.window_real:
        v = tm.get("climb")
        if v is None or not math.isfinite(v):
            continue
        t, w = min(twin, key=lambda p: abs(p[0] - tm.t))
        if abs(t - tm.t) <= 0.1:
            out.append((tm.t, v - w))
    return out


def climb_step(anomaly: Anomaly) -> tuple[float, float]:
    """(stepped, built): where the climb rate's departure from the twin's changed by at least CHANGE_MS around onset,
    stepped is 1 when nearly all of it came in one step between two samples, and built is 1 when no step held more
    than about half of it, as a vehicle's speed builds; both 0 where it barely changed or the window lacks the
    samples."""
    d = _departures(anomaly)
    before = [v for t, v in d if anomaly.onset_t - BEFORE_S[0] <= t < anomaly.onset_t - BEFORE_S[1]]
    after = [(t, v) for t, v in d if t >= anomaly.onset_t - BEFORE_S[1] - 0.1]  # from the last sample before
    if not before or len(after) < 2:
        return 0.0, 0.0
    level = statistics.median(before)
    # The change is the furthest the departure went from its level before, the way it ended.
    sign = math.copysign(1.0, after[-1][1] - level)
    change = max(sign * (x - level) for _, x in after)
    if change <= 0.0:
        return 0.0, 0.0
    # A step between samples k-1 and k, held by the next sample on and preceded by the one before it: its smallest
    # span, so that one noisy sample makes no step.
    v = [sign * x for _, x in after]
    steps = [min(v[k:k + 2]) - max(v[max(0, k - 2):k]) for k in range(1, len(v))
             if after[k][0] - after[k - 1][0] <= MAX_GAP_S]
    if not steps:
        return 0.0, 0.0
    size, share = ramp(change, CHANGE_MS), max(steps) / change
    return size * ramp(share, STEP_SHARE), size * ramp(share, BUILT_SHARE)
