"""Realistic characterisations for each fault class, for the bench, the tests and a dry run: Agent A's view of
the typical anomaly of the fault, with or without a past case that names it.
"""

import random

from aura import reasoning
from aura.common.schemas import Anomaly, Characterisation, RetrievedCase, SuspectedCause
from aura.common.taxonomy import Taxonomy
from aura.lab.fakes.samples import TYPICAL, build, jittered


def anomaly_for(label: str, rng: random.Random, *, anomaly_id: str, vehicle: str = "rov1",
                t: float = 100.0) -> Anomaly:
    """The typical anomaly of a ``label`` fault (lab/fakes/data/samples.toml), a little larger or smaller."""
    return build(jittered(TYPICAL[label], rng, (0.8, 1.5), (0.7, 1.3)), anomaly_id=anomaly_id, vehicle=vehicle, t=t)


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
