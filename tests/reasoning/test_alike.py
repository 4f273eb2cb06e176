"""What a similarity means: the calibrated probability of a shared cause, and how it weighs a retrieved case."""

import math

import msgspec
import pytest

from aura import reasoning
from aura.common.schemas import Anomaly, RetrievedCase, SearchHit, to_builtins
from aura.common.taxonomy import load_taxonomy
from aura.lab.fakes.samples import TYPICAL, build
from aura.reasoning import alike
from aura.reasoning.cases import components

TAXONOMY = load_taxonomy()


def test_the_shipped_calibration_reads_and_says_probabilities() -> None:
    found = alike.load()
    assert found.labels and found.relevant == reasoning.DEFAULT_WEIGHTS.min_case_score
    for model in (found.overall, *found.labels.values()):
        ps = [model.probability(s, s) for s in (0.6, 0.8, 1.0)]
        assert all(0.0 <= p <= 1.0 for p in ps)
    # a label it never saw (a cause an operator taught) is trusted as the least reliable label it did see
    for s in (0.7, 0.9, 0.97):
        taught = alike.probability(s, s, "never_seen")
        assert taught == min(m.probability(s, s) for m in found.labels.values())
        assert taught < found.overall.probability(s, s) and taught <= alike.probability(s, s, "magnetic_interference")
    without = msgspec.structs.replace(found, labels={})  # and with no label calibrated, the model of all labels
    assert alike.probability(0.9, 0.9, "never_seen", without) == found.overall.probability(0.9, 0.9)
    assert alike.probability(math.nan, 0.9, "tether_snag") == 0.0


def test_a_malformed_calibration_is_a_clear_error() -> None:
    with pytest.raises(ValueError, match=r"alike\.toml is malformed"):
        alike.parse("version = 1\n")
    with pytest.raises(ValueError, match=r"alike\.toml is malformed"):
        alike.parse("version = 1\nfitted_on = ''\nrelevant = 0.6\noverall = { bias = nan, where = 0, shown = 1 }\n")
    text = "version = 1\nfitted_on = 'x'\nrelevant = 0.6\noverall = { bias = -5, where = 0.5, shown = 6 }\n"
    assert alike.parse(text).overall.probability(1.0, 1.0) == pytest.approx(1 / (1 + math.exp(-1.5)))


def test_a_hit_carries_the_probability_that_it_shares_the_anomalys_cause() -> None:
    stored = to_builtins(build(TYPICAL["magnetic_interference"], anomaly_id="old"))
    hit = SearchHit(id="c1", score=1 / 61, payload={"label": "magnetic_interference", "anomaly": stored})
    near = reasoning.case_from_hit(hit, build(TYPICAL["magnetic_interference"]))
    far = reasoning.case_from_hit(hit, build(TYPICAL["buoyancy_loss"]))
    assert near is not None and far is not None and near.alike is not None and far.alike is not None
    where, shown = components(build(TYPICAL["magnetic_interference"]), msgspec.convert(stored, Anomaly))
    assert near.score == pytest.approx(0.5 * where + 0.5 * shown)
    assert near.alike == pytest.approx(alike.probability(where, shown, "magnetic_interference"))
    assert near.alike > far.alike
    unscored = reasoning.case_from_hit(hit)
    assert unscored is not None and unscored.alike is None


def test_a_case_counts_as_far_as_it_is_likely_to_be_of_the_anomalys_cause() -> None:
    anomaly = build(TYPICAL["water_current"])
    case = RetrievedCase(case_id="c1", label="tether_snag", score=0.95)
    uncalibrated = reasoning.belief_of(reasoning.rank(anomaly, TAXONOMY, [case]))["tether_snag"]
    likely = reasoning.belief_of(reasoning.rank(anomaly, TAXONOMY, [msgspec.structs.replace(case, alike=0.95)]))
    doubtful = reasoning.belief_of(reasoning.rank(anomaly, TAXONOMY, [msgspec.structs.replace(case, alike=0.4)]))
    alone = reasoning.belief_of(reasoning.rank(anomaly, TAXONOMY))
    assert likely["tether_snag"] > doubtful["tether_snag"]
    assert uncalibrated > doubtful["tether_snag"]
    # as likely as not or less: it adds nothing to its cause
    assert doubtful["tether_snag"] == pytest.approx(alone["tether_snag"], rel=1e-6)


def test_a_look_alike_case_that_is_no_twin_makes_a_question_not_a_confident_lead() -> None:
    anomaly = build(TYPICAL["entanglement_drag"])
    assert reasoning.rank(anomaly, TAXONOMY)[0].label == "entanglement_drag"  # the patterns lead with the drag
    assert "entanglement_drag" in alike.load().lookalikes["tether_snag"]  # and a snag's neighbours are often drags
    case = RetrievedCase(case_id="c1", label="tether_snag", score=0.95)

    def ranked(c: RetrievedCase) -> list[reasoning.Scored]:
        return reasoning.rank(anomaly, TAXONOMY, [c])

    doubtful = ranked(msgspec.structs.replace(case, alike=0.8))
    assert [s.label for s in doubtful[:2]] == ["entanglement_drag", "tether_snag"]
    assert doubtful[0].probability == pytest.approx(doubtful[1].probability, rel=1e-3)  # ask, do not lead
    assert any("held level with entanglement_drag" in e for e in doubtful[1].evidence)
    # a case surely of its own cause, or a twin of this very anomaly, is the operator's reading: it leads
    assert ranked(msgspec.structs.replace(case, alike=0.95))[0].label == "tether_snag"
    assert ranked(msgspec.structs.replace(case, alike=0.8, score=0.99))[0].label == "tether_snag"
    assert alike.held_to_look_alikes({"tether_snag": 1.0}, [case], {}, 0.98) == {}
