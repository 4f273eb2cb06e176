"""A twin of a case the operator corrected: the operator's own reading of this very signature.

The calibration (:mod:`~aura.reasoning.alike`) says how often a case this alike shares the anomaly's cause, over the
pairs it was fitted on; it knows nothing of a cause an operator taught (trusted as the least reliable label it saw)
and little of the last hundredths of a similarity. Where the agents led with X, the operator confirmed Y, and the
next anomaly is a full twin of that case (``label_models.TWIN[1]`` alike or more) while the patterns lead with X
again, the same confident mistake is about to repeat: the case is evidence of what this signature is, not a
neighbour whose cause may differ, and it counts as a twin in full, however little the calibration trusts its label
(and as much where the patterns already lead with Y: the twin is what settles the two).
Measured on the development seasons (EVALUATION.md, "A taught cause on its 2nd encounter, run by run").
"""

from aura.common.schemas import RetrievedCase
from aura.reasoning.label_models import TWIN


def repeats_a_correction(case: RetrievedCase, lead: str | None) -> bool:
    """Whether ``case`` is a full twin of the anomaly that corrected the agents where the patterns lead with one of the
    two causes at issue (``lead``): the one it overturned (the mistake repeats) or the one it confirmed."""
    return (lead is not None and case.overturned is not None and lead in (case.overturned, case.label)
            and case.score >= TWIN[1])


def calibrated(case: RetrievedCase, lead: str | None) -> float | None:
    """The calibrated probability that caps ``case``'s weight in the ranking: none for a twin of a correction the
    patterns are about to repeat (:func:`repeats_a_correction`), else the case's own (``RetrievedCase.alike``)."""
    return None if repeats_a_correction(case, lead) else case.alike
