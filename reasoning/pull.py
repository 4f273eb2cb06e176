"""Whether the vehicle was slowed along its own way, as added drag does, or pushed off it, as a current or a tether
does.

Line or weed on the frame multiplies the water's drag on the vehicle: the force it adds lies against the vehicle's
own velocity through the water and grows with it, so the velocity it takes away lies along the way the vehicle was
going, never more than the vehicle had, and a vehicle at rest loses nothing. A water current carries the vehicle,
and a tether pulls it, the same way whatever the vehicle's own way: across it, ahead, or from rest. What neither
tells is a push straight against the vehicle's way (a current head-on, a tether pulling from behind), which slows it
as a drag does: there both cues stay as they are and the checks must part them.

The vehicle's own way is its velocity before onset, against which its change since is read (the twin's change over
the same spans taken off, for the pilot's own commands): where the hold test raised the event, its settled
velocities under the held sticks in the body frame; otherwise the window's ground velocity (north, east and down) as
medians, since the twin's jumps for a sample where it is set back onto the vehicle's state.
"""

import math
from collections.abc import Sequence

from aura.common.schemas import Anomaly, Telemetry
from aura.reasoning.signature import median_reading, ramp

# Seconds before onset over which the vehicle's way is taken (a fault's start lies up to about 0.3 s before onset).
BEFORE_S = (1.5, 0.4)
# The largest share of the vehicle's speed a drag takes away: a line that quintuples the drag slows a vehicle whose
# drag is mostly quadratic by 1 - 1/sqrt(5), about 55%, one whose drag is linear by 80%.
MAX_SLOWED = 0.8
# m/s of velocity change (beyond what a drag could take, for `pushed`) at which a cue starts and counts fully: the
# window's velocities are medians of samples with about 0.03-0.05 m/s of noise each.
CHANGE_MS = (0.06, 0.15)
CHANNELS = ("vn", "ve", "vd")


def _medians(samples: Sequence[Telemetry], since: float, until: float) -> tuple[float, ...] | None:
    """The median of each of CHANNELS over the samples in [since, until), or None where one has none."""
    within = [tm for tm in samples if since <= tm.t < until]
    out = tuple(median_reading(within, name) for name in CHANNELS)
    return None if any(v is None for v in out) else tuple(v for v in out if v is not None)


def way_and_change(anomaly: Anomaly) -> tuple[tuple[float, ...], tuple[float, ...]] | None:
    """(the vehicle's own velocity before onset, its change since less the twin's), in m/s: the hold test's settled
    surge and sway where it raised the event, else the window's north, east and down; None without them."""
    held = anomaly.held
    if held is not None:
        return ((held.surge_before, held.sway_before),
                (held.surge_now - held.surge_before, held.sway_now - held.sway_before))
    start, end = anomaly.onset_t - BEFORE_S[0], anomaly.onset_t - BEFORE_S[1]
    real_before = _medians(anomaly.window_real, start, end)
    real_after = _medians(anomaly.window_real, anomaly.onset_t, math.inf)
    twin_before = _medians(anomaly.window_twin, start, end)
    twin_after = _medians(anomaly.window_twin, anomaly.onset_t, math.inf)
    if real_before is None or real_after is None or twin_before is None or twin_after is None:
        return None
    change = tuple((ra - rb) - (ta - tb) for ra, rb, ta, tb in zip(real_after, real_before, twin_after, twin_before,
                                                                       strict=True))
    return real_before, change


def pull(anomaly: Anomaly) -> tuple[float, float]:
    """(slowed, pushed): slowed is 1 where the vehicle's velocity changed by CHANGE_MS or more and nearly all of it is
    a loss along its own way, within what a drag can take; pushed is 1 where CHANGE_MS or more of the change is what
    no drag gives (across the way, ahead, beyond the vehicle's own speed, or from rest). Both 0 without the
    velocities or where they barely changed."""
    found = way_and_change(anomaly)
    if found is None:
        return 0.0, 0.0
    way, change = found
    size = math.sqrt(sum(c * c for c in change))
    if size <= 0.0:
        return 0.0, 0.0
    speed2 = sum(w * w for w in way)
    # The most of the change a drag explains: a loss of a share of the vehicle's own way, at most MAX_SLOWED of it.
    share = min(MAX_SLOWED, max(0.0, -sum(w * c for w, c in zip(way, change, strict=True)) / speed2)) \
        if speed2 > 0.0 else 0.0
    beyond = math.sqrt(sum((c + share * w) ** 2 for w, c in zip(way, change, strict=True)))
    slowed = ramp(size - beyond, CHANGE_MS) * ramp(beyond / size, (0.5, 0.25))
    return slowed, ramp(beyond, CHANGE_MS)
