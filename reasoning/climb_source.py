"""Whether the climb reading and the vehicle's own vertical velocity part, or move together.

The climb reading (VFR_HUD `climb`) is the pressure sensor's rate; the vertical velocity (GLOBAL_POSITION_INT `vd`)
is the navigation's. Where the two come from different sensors (a velocity aided by a DVL or inertial dead reckoning
rather than by the pressure sensor alone; AURA's simulator gives `vd` as the vehicle's velocity with its own noise),
any force that moves the vehicle (a weight lost or gained, a thruster, a tether) moves both alike, and only a pressure
sensor going wrong parts them: a drift moves the reading by its rate while the vehicle goes where its thrusters take
it. So `climb_apart` speaks for a drifting reading, and `climb_shared` (the climb departed from the twin's and the
vertical velocity went with it) for a real motion, against a reading.

Where both are one estimate reported twice, nothing can part them: `climb_apart` stays 0 there, never wrong. Whether
they are two is read from the window before onset (their difference's spread, as the depths test decides from the data
whether a vehicle has two water sensors, `aura.reasoning.depths`): identical readings close the gate. ArduSub sends
both from its EKF's one state but in two messages at different moments, so in motion they differ by timing (the real
log under /work/shared/data/ardusub: 0.02 m/s a window) and the gate stays open: there `climb_shared` reads any
vertical departure as shared, a drift's included (EVALUATION.md, "The climb reading against the vehicle's own
velocity").
"""

import math
import statistics

from aura.common.schemas import Anomaly, Telemetry
from aura.reasoning.signature import ramp

# Seconds before the event's onset up to which the window is the level before the change (a weight's or a drift's
# change starts up to about 0.5 s before the detector's onset), and from which the samples are the change.
BEFORE_S = 0.8
AFTER_S = 0.2
# The spread (m/s a sample) of climb + vd before onset at which the two count as separate sources, from none to
# fully: one estimate reported twice differs by GLOBAL_POSITION_INT's cm/s rounding, two sensors by their noise (the
# simulator's: 0.03 m/s).
SOURCES_MS = (0.005, 0.01)
# m/s by which the two parted at which `climb_apart` starts and counts fully (the smallest drift in the taxonomy is
# 0.05 m/s), and how many standard errors of that change it must be besides.
APART_MS = (0.04, 0.07)
APART_Z = (3.0, 5.0)
# m/s of the climb's departure from the twin's at which `climb_shared` starts and counts fully, and the share of it by
# which the two sources may part and still count as shared (fully up to the first, not at all from the second).
CLIMB_MS = (0.04, 0.07)
SHARED = (0.3, 0.6)
MIN_BEFORE = 8  # samples before onset needed to tell the sources' spread


def _pairs(samples: list[Telemetry]) -> list[tuple[float, float, float]]:
    """(t, climb, climb + vd) per sample with both readings (climb up positive, vd down positive)."""
    out = []
    for tm in samples:
        c, v = tm.get("climb"), tm.get("vd")
        if c is not None and v is not None and math.isfinite(c) and math.isfinite(v):
            out.append((tm.t, c, c + v))
    return out


def _twin_climb(anomaly: Anomaly, t: float) -> float | None:
    best: tuple[float, float] | None = None
    for tm in anomaly.window_twin:
        c = tm.get("climb")
        if c is not None and math.isfinite(c) and (best is None or abs(tm.t - t) < abs(best[0] - t)):
            best = (tm.t, c)
    return None if best is None or abs(best[0] - t) > 0.1 else best[1]


def climb_source(anomaly: Anomaly) -> tuple[float, float]:
    """(apart, shared) in [0, 1]: how surely the climb reading parted from the vertical velocity since onset, and how
    surely it departed from the twin's with the vertical velocity going along; both 0 where the two are one estimate,
    or the window lacks the samples."""
    pairs = _pairs(anomaly.window_real)
    before = [p for p in pairs if p[0] < anomaly.onset_t - BEFORE_S]
    after = [p for p in pairs if p[0] >= anomaly.onset_t - AFTER_S]
    if len(before) < MIN_BEFORE or not after:
        return 0.0, 0.0
    gaps = [d for _, _, d in before]
    spread = statistics.pstdev(gaps)
    sources = ramp(spread, SOURCES_MS)
    if sources <= 0.0:
        return 0.0, 0.0
    # Two sensors of one motion agree on average: what the climb reading carries that the vehicle's velocity does not
    # is the gap's level since onset (a drift begun well before the detector's onset is in the whole window).
    parted = statistics.median(d for _, _, d in after)
    error = spread / math.sqrt(len(after))
    apart = sources * ramp(abs(parted), APART_MS) * ramp(abs(parted) / error, APART_Z)
    now = [c - w for t, c, _ in after if (w := _twin_climb(anomaly, t)) is not None]
    if not now:
        return apart, 0.0
    climbed = statistics.median(now)
    shared = sources * ramp(abs(climbed), CLIMB_MS) * ramp(abs(parted) / max(abs(climbed), 1e-9), SHARED[::-1])
    return apart, shared * (1.0 - apart)
