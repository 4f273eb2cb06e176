"""Realistic characterisations for each fault class, for the bench, the tests and a dry run.

A signature is built on the channels the taxonomy says a fault shows in, with deviations of a size
the detector reports near its threshold, in the vehicle's MAVLink units.
"""

import random

from aura.common.channels import CHANNELS
from aura.common.schemas import Anomaly, Characterisation, RetrievedCase, SignatureEntry, SuspectedCause
from aura.common.taxonomy import Taxonomy

# Typical (expected, deviation) in MAVLink units per channel, for a fault near the smallest it must catch.
_TYPICAL: dict[str, tuple[float, float]] = {
    "roll": (0.0, 0.17), "pitch": (0.0, 0.17), "yaw": (0.03, 0.6), "heading": (2.0, 33.0),
    "roll_rate": (0.0, 0.05), "pitch_rate": (0.0, 0.05), "yaw_rate": (0.0, 0.2),
    "groundspeed": (0.5, -0.2), "climb": (0.0, -0.15), "depth": (-5000.0, -400.0),
    "vn": (40.0, -25.0), "ve": (0.0, 20.0), "vd": (0.0, 15.0),
    "servo1": (1600.0, 120.0), "servo2": (1600.0, -90.0), "servo5": (1500.0, 110.0), "servo6": (1500.0, -80.0),
}
_GROUPS = {"servo_horizontal": ("servo1", "servo2"), "servo_vertical": ("servo5", "servo6")}


def signature_channels(label: str, taxonomy: Taxonomy) -> list[str]:
    found: list[str] = []
    for name in taxonomy.fault(label).channels:
        for channel in _GROUPS.get(name, (name,)):
            if channel in _TYPICAL and channel not in found:
                found.append(channel)
    return found


def anomaly_for(label: str, taxonomy: Taxonomy, rng: random.Random, *, anomaly_id: str, vehicle: str = "rov1",
                t: float = 100.0) -> Anomaly:
    channels = signature_channels(label, taxonomy)
    weights = [rng.uniform(0.5, 1.5) * (2.0 if i < 2 else 1.0) for i in range(len(channels))]
    total = sum(weights)
    signature = []
    for channel in channels:
        c = CHANNELS[channel]
        expected, deviation = _TYPICAL[channel]
        deviation *= rng.uniform(0.8, 1.6)
        signature.append(SignatureEntry(channel=channel, mavlink_msg=c.mavlink_msg, field=c.field,
                                        unit=c.mavlink_unit, expected=expected, observed=expected + deviation,
                                        deviation=deviation))
    md2 = rng.uniform(20.0, 60.0)
    return Anomaly(vehicle=vehicle, t=t, id=anomaly_id, onset_t=t - 2.0, detected_t=t, md2=md2, threshold=16.8,
                   dof=6, p_value=1e-4, contributions={ch: w / total for ch, w in zip(channels, weights, strict=True)},
                   signature=signature, mode="STABILIZE", frame="vectored")


def characterisation_for(label: str, taxonomy: Taxonomy, seed: int = 0, *, anomaly_id: str | None = None,
                         vehicle: str = "rov1", t: float = 100.0, primed: bool = False) -> Characterisation:
    """Agent A's characterisation of a ``label`` fault: facts only, or (primed) naming it from a past case."""
    rng = random.Random(f"{label}:{seed}")
    aid = anomaly_id or f"a{seed:04d}-{label}"
    anomaly = anomaly_for(label, taxonomy, rng, anomaly_id=aid, vehicle=vehicle, t=t)
    facts = "; ".join(f"observed {e.mavlink_msg}.{e.field} is {e.observed:.0f} {e.unit}, while expected is "
                      f"{e.expected:.0f} {e.unit}" for e in anomaly.signature[:3])
    symptoms = [f"{e.channel} off by {e.deviation:+.3g} {e.unit}" for e in anomaly.signature]
    if not primed:
        return Characterisation(vehicle=vehicle, t=t, anomaly=anomaly, text=facts.capitalize() + ".",
                                symptoms=symptoms, backend="rules (deterministic)", elapsed_ms=3.0)
    fault = taxonomy.fault(label)
    case = RetrievedCase(case_id=f"case-{label}-1", label=label, score=rng.uniform(0.75, 0.95),
                         lesson=f"Last time this was {fault.title.lower()}.")
    return Characterisation(vehicle=vehicle, t=t, anomaly=anomaly,
                            text=f"{facts.capitalize()}. Past case {case.case_id} suggests {fault.title.lower()}.",
                            symptoms=symptoms, suspected=SuspectedCause(label=label, confidence=0.8),
                            check=fault.confirm[0] if fault.confirm else None, retrieved=[case],
                            backend="rules (deterministic)", elapsed_ms=4.0)
