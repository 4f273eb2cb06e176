"""Whether the vehicle moved against its vertical outputs' step or not: a weight they hold it against, or a depth
reading they follow.

A weight change and a drifting depth sensor both step the vertical outputs under held sticks. A vehicle grown
heavier (or lighter) sinks (rises) first, and the depth controller's step answers that motion: the vehicle's own
vertical velocity parts from the twin's against the way the outputs now push. A drifting reading moves no vehicle:
the controller follows the number, the vehicle goes the way the outputs push it, never against them. But ArduSub's
vertical speed (GLOBAL_POSITION_INT's `vd`, VFR_HUD's climb: one EKF state) follows the depth reading, so a drift
that has just started reads as a vehicle moving against the step until the controller has followed it; what tells
the two apart then is how the climb changed (`climb_step`).

Measured on the detector's anomalies of both faults over the five pilot profiles while the commands held the depth
(EVALUATION.md, "Telling a depth drift from a weight change"): raised by the outputs test, a weight change moved the
vehicle 0.034-0.09 m/s against its outputs' step, a depth drift at most 0.011 m/s; that was with a simulator whose
`vd` was the true speed (EVALUATION.md, "The simulator's vertical speed as the autopilot estimates it").
"""

import math
import statistics

from aura.common.schemas import Anomaly, Telemetry
from aura.reasoning.climb_step import climb_step
from aura.reasoning.signature import ramp

# m/s of vertical velocity against the outputs' push (relative to the twin's) at which it starts and fully counts.
AGAINST_MS = (0.015, 0.03)
# The twin's median vertical speed over the window (m/s) up to which the commands held the depth (the cue counts
# fully) and from which they moved the vehicle up or down (it is silent): in a commanded climb or descent the drag of
# the manoeuvre, not a weight or a reading, parts the two, and line on the frame does that too.
HOLDING_MS = (0.06, 0.03)


def _speeds(samples: list[Telemetry], since: float = -math.inf) -> list[float]:
    return [v for tm in samples if tm.t >= since and (v := tm.get("vd")) is not None and math.isfinite(v)]


def climb_departure(anomaly: Anomaly) -> float | None:
    """How much faster the vehicle climbed from onset on than the twin over the window (m/s, up positive; `vd` is
    down-positive): medians, as the twin's speed jumps for a sample where it is set back onto the vehicle's state,
    which also makes the twin no reference for a departure since before onset. None without the speeds."""
    real, twin = _speeds(anomaly.window_real, anomaly.onset_t), _speeds(anomaly.window_twin)
    if not real or not twin:
        return None
    return statistics.median(twin) - statistics.median(real)


def depth_held(anomaly: Anomaly) -> float:
    """How surely the pilot's commands held the depth over the window: 1 while the twin, which flies them, kept its
    vertical speed under HOLDING_MS[1], 0 from HOLDING_MS[0]; 0 without the twin's vertical speed. The median, as
    the twin's speed jumps for a sample where it is set back onto the vehicle's state."""
    speeds = [abs(v) for v in _speeds(anomaly.window_twin)]
    return ramp(statistics.median(speeds), HOLDING_MS) if speeds else 0.0


def lift_against(anomaly: Anomaly, lift: float, size: float, stepped: float | None = None) -> tuple[float, float]:
    """(against, unopposed) for vertical outputs whose mean push departs by `lift` µs (up positive, as the `lift_up`
    cue reads it), which counts `size` in [0, 1] (the lift cues' own). Against: the vehicle's climb parted from the
    twin's the other way than the outputs push, as a weight moves it. Unopposed: the outputs pushed and the vehicle
    did not move against them. Both scaled by `size` and by how surely the commands held the depth (`depth_held`),
    and silent as far as the climb stepped (`climb_step`): a stepped climb is a reading's, not the vehicle's motion,
    so it says nothing of what the vehicle did against its outputs (`stepped`: `climb_step`'s first, where the caller
    has it already); 0, 0 without the windows."""
    climb = climb_departure(anomaly)
    size *= depth_held(anomaly) * (1.0 - (climb_step(anomaly)[0] if stepped is None else stepped))
    if climb is None or size <= 0.0:
        return 0.0, 0.0
    against = ramp(-math.copysign(1.0, lift) * climb, AGAINST_MS)
    return size * against, size * (1.0 - against)
