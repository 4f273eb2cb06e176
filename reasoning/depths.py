"""Whether the vehicle's two water-pressure sensors parted.

Two sensors on one frame read one water column: whatever moves the vehicle (a lost thruster, a buoyancy change, a
current, a tether) moves both alike, so their difference holds still (ArduSub SITL's nominal dives and its other
faults: within 3.4 standard errors of its step). Only a sensor going wrong parts them: a depth sensor drifting, its
zero creeping, its reading stuck. The detector's depths test says how far they parted (`Anomaly.depths`, on any
event of a vehicle that shows two water sensors); a vehicle with one depth sensor and an enclosure barometer, as a
BlueROV2, has no such reading, and the cue stays 0.
"""

from aura.common.schemas import Anomaly, DepthsApart
from aura.reasoning.signature import ramp

# The difference's step, in standard errors, at which the cue starts and counts fully: above the most that nominal
# running shows (3.4 on ArduSub SITL), full where the detector's depths test raises (5 by default).
APART_Z = (3.5, 5.0)


def depths_apart(anomaly: Anomaly) -> float:
    """0 where the two water sensors still agree (or the vehicle has not two), rising to 1 as they part."""
    return 0.0 if anomaly.depths is None else ramp(abs(anomaly.depths.z), APART_Z)


def depths_fact(apart: DepthsApart) -> str:
    """What the depths test saw, in plain words and hPa (the vehicle's own unit)."""
    moved1 = (apart.first_now - apart.first_before) / 100.0
    moved2 = (apart.second_now - apart.second_before) / 100.0
    depth = apart.depth_now - apart.depth_before
    return (f"The two water-pressure sensors parted: SCALED_PRESSURE moved {moved1:+.1f} hPa and SCALED_PRESSURE2 "
            f"{moved2:+.1f} hPa while the reported depth moved {depth:+.2f} m ({abs(apart.z):.1f} standard errors "
            f"of their difference, {apart.spread / 100.0:.1f} hPa a sample).")
