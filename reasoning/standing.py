"""What memory may take from the patterns' reading of an anomaly.

A retrieved case of another cause than the one the patterns lead with is evidence against that reading only as far
as it is nearer than the leader's own case: where memory holds a case of each about as alike, the cases cannot
tell the two apart and the patterns must (measured on the development seasons, EVALUATION.md, "A memory that
never makes a diagnosis worse").
"""

from collections.abc import Mapping

from aura.common.schemas import RetrievedCase
from aura.reasoning.label_models import TWIN
from aura.reasoning.signature import ramp


def beyond_leaders_case(case: RetrievedCase, lead: str | None, nearest: Mapping[str, float],
                        case_ramp: tuple[float, float]) -> float:
    """How much of its weight a case keeps against the patterns' leader ``lead`` (1 in full), given the nearest
    retrieved case of each label (``nearest``): in full where no case of the leader was retrieved, for a case of
    the leader itself, or for a twin of the anomaly (the operator's reading of this very signature, a correction
    that must teach); otherwise rising from none, as alike as the leader's case, to full, nearer by the width of
    ``case_ramp`` (the span over which a case's own weight rises)."""
    rival = nearest.get(lead) if lead is not None else None
    if rival is None or case.label == lead or case.score >= TWIN[0]:
        return 1.0
    return ramp(case.score - rival, (0.0, case_ramp[1] - case_ramp[0]))
