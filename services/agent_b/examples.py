"""Realistic characterisations for each fault class, for the bench, the tests and a dry run.

A signature is built on the channels the taxonomy says a fault shows in, with deviations of a size
the detector reports near its threshold, in the vehicle's MAVLink units.
"""

import math
import random

from aura.common import reasoning
from aura.common.channels import CHANNELS
from aura.common.schemas import Anomaly, Characterisation, RetrievedCase, SignatureEntry, SuspectedCause
from aura.common.taxonomy import Taxonomy

DEG = math.pi / 180.0

# Per fault: (channel, expected in SI, deviation in SI, weight in MD²), the shape its pattern describes,
# near the smallest magnitude the detector must catch. Deviations and weights are jittered per seed.
ROWS: dict[str, list[tuple[str, float, float, float]]] = {
    "thruster_failure": [("servo4", 1620, 260, 5.0), ("servo3", 1620, 25, 0.4), ("yaw_rate", 0.0, 0.30, 3.0),
                         ("heading", 40 * DEG, 12 * DEG, 1.0)],
    "thruster_degradation": [("servo1", 1600, 95, 5.0), ("servo2", 1600, 12, 0.3), ("yaw_rate", 0.0, 0.12, 3.0),
                             ("heading", 40 * DEG, 5 * DEG, 1.0)],
    "tether_snag": [("vn", 0.5, -0.4, 3.0), ("groundspeed", 0.5, -0.4, 1.0), ("servo1", 1650, 95, 1.5),
                    ("servo2", 1650, 90, 1.5), ("servo3", 1650, 92, 1.5), ("servo4", 1650, 96, 1.5)],
    "payload_shift": [("roll", 0.0, 11 * DEG, 5.0), ("servo5", 1500, 75, 2.0), ("servo6", 1500, -70, 2.0)],
    "magnetic_interference": [("heading", 10 * DEG, 30 * DEG, 6.0), ("yaw", 10 * DEG, 30 * DEG, 3.0),
                              ("yaw_rate", 0.0, 0.01, 0.1), ("servo1", 1500, 30, 0.4)],
    "buoyancy_loss": [("depth", 5.0, 0.5, 4.0), ("climb", 0.0, -0.2, 2.0), ("servo5", 1530, -85, 1.5),
                      ("servo6", 1530, -82, 1.5)],  # below neutral: the verticals push down above it
    "depth_sensor_drift": [("depth", 5.0, -0.6, 6.0), ("climb", 0.0, 0.15, 3.0), ("servo5", 1500, 30, 0.5),
                           ("servo6", 1500, 32, 0.5)],
    "entanglement_drag": [("groundspeed", 1.0, -0.45, 6.0), ("vn", 1.0, -0.45, 3.0), ("yaw_rate", 0.2, -0.08, 1.0)],
    "water_current": [("vn", 0.0, 0.25, 4.5), ("ve", 0.0, 0.12, 2.0), ("groundspeed", 0.0, 0.28, 3.0)],
}


def anomaly_for(label: str, rng: random.Random, *, anomaly_id: str, vehicle: str = "rov1",
                t: float = 100.0) -> Anomaly:
    rows = ROWS[label]
    signature, weights = [], {}
    for name, expected, deviation, weight in rows:
        ch = CHANNELS[name]
        observed = expected + deviation * rng.uniform(0.8, 1.5)
        e, o = ch.as_mavlink(expected), ch.as_mavlink(observed)
        dev = (o - e + 180.0) % 360.0 - 180.0 if name == "heading" else o - e
        signature.append(SignatureEntry(channel=name, mavlink_msg=ch.mavlink_msg, field=ch.field,
                                        unit=ch.mavlink_unit, expected=e, observed=o, deviation=dev))
        weights[name] = weight * rng.uniform(0.7, 1.3)
    total = sum(weights.values())
    md2 = rng.uniform(20.0, 60.0)
    return Anomaly(vehicle=vehicle, t=t, id=anomaly_id, onset_t=t - 2.0, detected_t=t, md2=md2, threshold=16.8,
                   dof=6, p_value=1e-4, contributions={k: v / total for k, v in weights.items()},
                   signature=signature, mode="STABILIZE", frame="vectored")


def characterisation_for(label: str, taxonomy: Taxonomy, seed: int = 0, *, anomaly_id: str | None = None,
                         vehicle: str = "rov1", t: float = 100.0, primed: bool = False) -> Characterisation:
    """Agent A's characterisation of a ``label`` fault: facts only, or (primed) naming it from a past case."""
    rng = random.Random(f"{label}:{seed}")
    aid = anomaly_id or f"a{seed:04d}-{label}"
    anomaly = anomaly_for(label, rng, anomaly_id=aid, vehicle=vehicle, t=t)
    facts = " ".join(reasoning.facts(anomaly, limit=3))
    symptoms = [f"{e.channel} off by {e.deviation:+.3g} {e.unit}" for e in anomaly.signature]
    if not primed:
        return Characterisation(vehicle=vehicle, t=t, anomaly=anomaly, text=facts,
                                symptoms=symptoms, backend="rules (deterministic)", elapsed_ms=3.0)
    fault = taxonomy.fault(label)
    case = RetrievedCase(case_id=f"case-{label}-1", label=label, score=rng.uniform(0.75, 0.95),
                         lesson=f"Last time this was {fault.title.lower()}.")
    return Characterisation(vehicle=vehicle, t=t, anomaly=anomaly,
                            text=f"{facts} Past case {case.case_id} suggests {fault.title.lower()}.",
                            symptoms=symptoms, suspected=SuspectedCause(label=label, confidence=0.8),
                            check=fault.confirm[0] if fault.confirm else None, retrieved=[case],
                            backend="rules (deterministic)", elapsed_ms=4.0)
