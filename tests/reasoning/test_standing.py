"""What memory may take from the patterns' reading: a confident, right reading stands against a case of another cause
no nearer than its own, a correction still teaches, and a taught cause whose cases share no cue teaches no pattern."""

import random

import msgspec

from aura import reasoning
from aura.common.schemas import Anomaly, RetrievedCase, SearchHit, SearchResult, encode, to_builtins
from aura.common.taxonomy import load_taxonomy
from aura.lab.fakes.samples import TYPICAL, build, jittered
from aura.reasoning import alike, label_models, standing
from aura.reasoning.cases import components
from aura.reasoning.label_models import Example
from aura.services.agent_a.characterise import cases_from_replies

TAXONOMY = load_taxonomy()
SNAG = build(jittered(TYPICAL["tether_snag"], random.Random(0)))


def case(label: str, score: float, alike: float, overturned: str | None = None, cid: str = "") -> RetrievedCase:
    return RetrievedCase(case_id=cid or label, label=label, score=score, alike=alike, overturned=overturned)


def belief(cases: list[RetrievedCase]) -> dict[str, float]:
    return reasoning.belief_of(reasoning.rank(SNAG, TAXONOMY, cases))


def test_a_confident_reading_is_not_overturned_by_a_case_of_another_cause_no_nearer_than_its_own() -> None:
    assert belief([])["tether_snag"] > reasoning.CONFIDENT
    drag = case("entanglement_drag", 0.93, 0.75)
    # alone, the drag's case takes the reading below the confirmation level
    assert belief([drag])["tether_snag"] < reasoning.CONFIDENT
    # beside the snag's own case as alike, the cases cannot tell the two apart: the patterns do
    both = belief([drag, case("tether_snag", 0.925, 0.6)])
    assert both["tether_snag"] > reasoning.CONFIDENT
    # a case well nearer than the leader's own is evidence against it, and counts
    assert belief([drag, case("tether_snag", 0.86, 0.6)])["tether_snag"] < both["tether_snag"] - 0.05


def test_a_correction_still_teaches_the_next_anomaly_like_it() -> None:
    # the operator confirmed a current where the agents led with the snag: the next anomaly like it is not misread,
    # though memory also holds a case of the snag
    twin = case("water_current", 0.985, 0.8, overturned="tether_snag")
    ranked = reasoning.rank(SNAG, TAXONOMY, [twin, case("tether_snag", 0.9, 0.6)])
    assert ranked[0].label == "water_current"


def test_a_case_keeps_its_weight_where_memory_holds_no_case_of_the_leader() -> None:
    drag = case("entanglement_drag", 0.93, 0.75)
    assert standing.beyond_leaders_case(drag, "tether_snag", {"entanglement_drag": 0.93}, (0.85, 0.9)) == 1.0
    nearest = {"entanglement_drag": 0.93, "tether_snag": 0.92}
    assert standing.beyond_leaders_case(drag, "tether_snag", nearest, (0.85, 0.9)) < 0.5
    assert standing.beyond_leaders_case(case("tether_snag", 0.92, 0.6), "tether_snag", nearest, (0.85, 0.9)) == 1.0


def test_a_case_of_a_cause_the_patterns_rule_out_loses_its_weight_unless_it_is_a_twin() -> None:
    best = 9.0
    assert label_models.credence(best - 9.0, best, 0.9) == 0.0  # 9 nats behind: a look-alike
    assert label_models.credence(best - 1.0, best, 0.9) == 1.0
    assert label_models.credence(best - 9.0, best, 0.99) == 1.0  # the operator's reading of this very signature
    # a depth drift whose lift goes unopposed rules out a weight change: a buoyancy case 0.9 alike is a look-alike
    drift = build(jittered(TYPICAL["depth_sensor_drift"], random.Random(3)))
    ruled_out = case("buoyancy_loss", 0.9, 0.9)
    assert reasoning.belief_of(reasoning.rank(drift, TAXONOMY, [ruled_out]))["buoyancy_loss"] < 0.01


def _examples(label: str, patterns: list[str]) -> list[Example]:
    return [Example(label, reasoning.cues(build(jittered(TYPICAL[p], random.Random(i)))))
            for i, p in enumerate(patterns)]


def test_a_taught_cause_whose_cases_share_no_cue_teaches_no_pattern() -> None:
    scattered = _examples("thruster_spinning_backwards", ["magnetic_interference", "buoyancy_loss"])
    assert label_models.agreement(scattered) < label_models.AGREE[0]
    models = {m.label: m for m in label_models.fit(scattered, TAXONOMY)}
    assert "thruster_spinning_backwards" not in models or not models["thruster_spinning_backwards"].weights
    # cases that agree teach their pattern, and one case is a model too (nothing yet says it varies)
    alike = _examples("ballast_weight_lost", ["buoyancy_loss", "buoyancy_loss"])
    assert label_models.agreement(alike) >= label_models.AGREE[1]
    assert next(m for m in label_models.fit(alike, TAXONOMY) if m.label == "ballast_weight_lost").weights
    assert label_models.agreement(scattered[:1]) == 1.0


def test_a_taught_cause_whose_cases_agree_is_trusted_as_a_calibrated_cause_and_one_whose_cases_scatter_is_not() -> None:
    alike_ones = _examples("ballast_weight_lost", ["buoyancy_loss", "buoyancy_loss", "buoyancy_loss"])
    scattered = _examples("thruster_spinning_backwards", ["magnetic_interference", "buoyancy_loss", "payload_shift"])
    models = label_models.fit([*alike_ones, *scattered], TAXONOMY)
    by_label = {m.label: m for m in models}
    assert by_label["ballast_weight_lost"].agreement >= label_models.AGREE[1]
    assert label_models.agreeing(models) == {"ballast_weight_lost"}
    assert label_models.agreeing([msgspec.structs.replace(by_label["ballast_weight_lost"], cases=1)]) == frozenset()
    stored = to_builtins(build(TYPICAL["buoyancy_loss"], anomaly_id="old"))
    now = build(jittered(TYPICAL["buoyancy_loss"], random.Random(4)))
    hit = SearchHit(id="c1", score=1 / 61, payload={"label": "ballast_weight_lost", "anomaly": stored})
    trusted = reasoning.case_from_hit(hit, now, label_models.agreeing(models))
    least = reasoning.case_from_hit(hit, now)
    assert trusted is not None and least is not None and trusted.alike is not None and least.alike is not None
    where, shown = components(now, msgspec.convert(stored, Anomaly))
    assert trusted.alike == alike.load().overall.probability(where, shown) and trusted.alike > least.alike
    # the memory's reply carries it to Agent A, which reads the cases with it
    reply = encode(SearchResult(vehicle="rov1", t=0.0, hits=[hit], models=models))
    cases, _ = cases_from_replies([reply], 1.0, now)
    assert cases[0].alike == trusted.alike
