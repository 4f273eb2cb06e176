"""A full twin of a case the operator corrected counts in full, whatever the calibration trusts of its label."""

import random

from aura import reasoning
from aura.common.schemas import RetrievedCase
from aura.common.taxonomy import load_taxonomy
from aura.lab.fakes.samples import TYPICAL, build, jittered
from aura.reasoning import twins

TAXONOMY = load_taxonomy()
SNAG = build(jittered(TYPICAL["tether_snag"], random.Random(0)))


def case(score: float, overturned: str | None, label: str = "water_current", alike: float = 0.45) -> RetrievedCase:
    return RetrievedCase(case_id="c1", label=label, score=score, alike=alike, overturned=overturned)


def lead(cases: list[RetrievedCase]) -> tuple[str, float]:
    top = reasoning.rank(SNAG, TAXONOMY, cases)[0]
    return top.label, top.probability


def test_the_patterns_lead_with_the_snag_on_their_own() -> None:
    assert lead([])[0] == "tether_snag"


def test_a_full_twin_of_a_correction_is_not_repeated() -> None:
    # the agents led with the snag, the operator confirmed a current; the calibration holds a current's case this alike
    # only 45% likely to share its cause: as a neighbour it does not move the snag, as this signature's reading it does
    assert lead([case(0.985, None)])[0] == "tether_snag"
    assert lead([case(0.985, "tether_snag")])[0] == "water_current"


def test_a_near_twin_keeps_its_calibration() -> None:
    # 0.97 alike is near, not this very signature: the calibration caps it, and the patterns' reading stands
    assert not twins.repeats_a_correction(case(0.97, "tether_snag"), "tether_snag")
    assert lead([case(0.97, "tether_snag")])[0] == "tether_snag"


def test_a_twin_of_a_correction_settles_the_two_causes_at_issue_only() -> None:
    corrected = case(0.99, "entanglement_drag")
    assert twins.repeats_a_correction(corrected, "entanglement_drag")
    assert twins.repeats_a_correction(corrected, "water_current")  # the confirmed cause leads: the twin settles it
    assert not twins.repeats_a_correction(corrected, "tether_snag")  # another leader: the calibration stands
    assert twins.calibrated(corrected, "tether_snag") == corrected.alike
    assert twins.calibrated(corrected, "water_current") is None
    assert not twins.repeats_a_correction(case(0.99, None), "water_current")  # no correction, nothing repeats
