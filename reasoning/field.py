"""Whether the strength of the field the compass reads stepped.

The vehicle turning only turns the Earth's field in the compass's frame: its strength holds (ArduSub SITL's nominal
dives: 0.3 mG a sample on 461). Steel, a magnet or a current near the compass adds a field of its own and the
strength steps, before the heading the EKF gives has turned to it. The detector's compass test says how far
(`Anomaly.field`, on any event under held sticks of a vehicle that sends RAW_IMU); without it the cue stays 0.
"""

from aura.common.schemas import Anomaly, FieldStep
from aura.reasoning.signature import ramp

# The step, in standard errors, at which the cue starts and counts fully: the test's z is capped at its threshold
# times the step over the least that counts (15 mG), so half of it is a step of 7.5 mG at least; full where the
# detector's compass test raises (8 by default).
STEP_Z = (4.0, 8.0)


def field_stepped(anomaly: Anomaly) -> float:
    """0 where the field's strength held (or the vehicle sends no compass field), rising to 1 as it stepped."""
    return 0.0 if anomaly.field is None else ramp(abs(anomaly.field.z), STEP_Z)


def field_fact(field: FieldStep) -> str:
    """What the compass test saw, in plain words and mGauss (RAW_IMU's unit)."""
    before, now = field.before * 1e7, field.now * 1e7
    return (f"The strength of the magnetic field the compass reads stepped from {before:.0f} to {now:.0f} mG "
            f"({abs(field.z):.1f} standard errors, {field.spread * 1e7:.1f} mG a sample), which turning does not do.")
