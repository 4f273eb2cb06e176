"""What confirmed cases teach of their cause: the fit, its guards, and its reading of bad input."""

import math
import random

import msgspec
import pytest

from aura import reasoning
from aura.common.schemas import LabelModel, RetrievedCase, SearchResult, encode, to_builtins
from aura.common.taxonomy import load_taxonomy
from aura.lab.fakes.samples import TYPICAL, build, jittered
from aura.reasoning import label_models
from aura.reasoning.label_models import Example

TAXONOMY = load_taxonomy()


def example(label: str, pattern: str, seed: int = 0) -> Example:
    return Example(label, reasoning.cues(build(jittered(TYPICAL[pattern], random.Random(seed)))))


def leader(anomaly: object, models: list[LabelModel]) -> reasoning.Scored:
    return reasoning.rank(anomaly, TAXONOMY, models=models)[0]  # type: ignore[arg-type]


def test_no_case_teaches_nothing() -> None:
    assert label_models.fit([], TAXONOMY) == []


def test_a_correction_teaches_the_next_anomaly_like_it_and_a_look_alike_does_not_override_the_patterns() -> None:
    # the operator confirmed a current where the patterns read a dead thruster at 0.99
    anomaly = build(jittered(TYPICAL["thruster_failure"], random.Random(5)))
    assert leader(anomaly, []).label == "thruster_failure"
    twin = RetrievedCase(case_id="c1", label="water_current", score=0.98, overturned="thruster_failure")
    assert reasoning.rank(anomaly, TAXONOMY, [twin])[0].label == "water_current"  # not the same mistake again
    # a case merely 0.9 alike of a cause the patterns rule out is a look-alike: it loses its weight
    look_alike = msgspec.structs.replace(twin, score=0.9)
    belief = reasoning.belief_of(reasoning.rank(anomaly, TAXONOMY, [look_alike]))
    assert belief["thruster_failure"] > 0.9


def test_the_fit_moves_the_taught_cause_and_takes_from_the_one_that_held_its_probability() -> None:
    models = label_models.fit([example("water_current", "thruster_failure", s) for s in (1, 2)], TAXONOMY,
                              strength=0.03)
    taught = {m.label: m for m in models}
    assert taught["water_current"].cases == 2 and not taught["water_current"].learned
    assert max(taught["water_current"].weights.values()) > 0.0
    assert min(taught["thruster_failure"].weights.values()) < 0.0


def test_a_cause_outside_the_taxonomy_gets_its_model_from_its_cases_alone() -> None:
    models = label_models.fit([example("ballast_weight_lost", "buoyancy_loss", s) for s in (1, 2, 3)], TAXONOMY)
    learned = next(m for m in models if m.label == "ballast_weight_lost")
    assert learned.learned and learned.cases == 3
    taxonomy = label_models.with_learned(TAXONOMY, models)
    assert taxonomy.faults["ballast_weight_lost"].learned
    anomaly = build(jittered(TYPICAL["buoyancy_loss"], random.Random(9)))
    untaught = reasoning.belief_of(reasoning.rank(anomaly, taxonomy))["ballast_weight_lost"]
    ranked = reasoning.rank(anomaly, taxonomy, models=models)
    assert [s.label for s in ranked[:2]].count("ballast_weight_lost") == 1
    assert reasoning.belief_of(ranked)["ballast_weight_lost"] > 100 * untaught


def test_contradictory_cases_share_the_belief_and_one_case_is_a_model_too() -> None:
    same = example("frame_cracked", "tether_snag", 1)
    models = label_models.fit([same, Example("float_lost", same.cues)], TAXONOMY)
    lifts = label_models.lifts(same.cues, models, {}, TAXONOMY)
    assert lifts["frame_cracked"] > 0.5 and math.isclose(lifts["frame_cracked"], lifts["float_lost"], rel_tol=0.05)
    catalogued = label_models.fit([example("tether_snag", "tether_snag", 1),
                                   Example("water_current", example("tether_snag", "tether_snag", 1).cues)], TAXONOMY)
    assert {"tether_snag", "water_current"} <= {m.label for m in catalogued}
    one = label_models.fit([example("payload_shift", "payload_shift", 2)], TAXONOMY)
    assert next(m for m in one if m.label == "payload_shift").cases == 1


def test_strong_evidence_against_a_cause_is_not_overridden_by_what_was_learned(
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(label_models, "CATALOGUED", "all")
    model = LabelModel(label="buoyancy_loss", cases=4, weights={"lift_down": 20.0})
    found = {"lift_down": 1.0}
    prior = {"buoyancy_loss": -4.0}  # its hand-set pattern: a vehicle held down is not heavier
    assert label_models.lifts(found, [model], prior, TAXONOMY)["buoyancy_loss"] == 0.0
    assert label_models.lifts(found, [model], {"buoyancy_loss": 0.0}, TAXONOMY)["buoyancy_loss"] == 20.0


def test_a_retrieved_case_the_patterns_rule_out_loses_its_weight() -> None:
    anomaly = build(TYPICAL["magnetic_interference"], statustext="EKF3 IMU0 ground mag anomaly, yaw re-aligned")
    case = RetrievedCase(case_id="c1", label="buoyancy_loss", score=0.95)
    belief = reasoning.belief_of(reasoning.rank(anomaly, TAXONOMY, [case]))
    assert belief["magnetic_interference"] > 0.9
    assert label_models.credence(-10.0, 5.0) == 0.0 and label_models.credence(4.0, 5.0) == 1.0


def test_old_exports_and_non_finite_numbers_are_read_without_losing_a_case() -> None:
    good = to_builtins(build(TYPICAL["tether_snag"]))
    odd = dict(good)
    odd["contributions"] = {"heading": math.nan, "yaw_rate": 1.0}
    payloads = [{"case_id": "old", "label": "tether_snag"},  # an export from before anomalies were kept
                {"case_id": "bad", "label": "tether_snag", "anomaly": {"id": 3}},
                {"case_id": "nan", "label": "tether_snag", "anomaly": odd},
                {"case_id": "ok", "label": "tether_snag", "anomaly": good},
                {"case_id": "alarm", "label": "false_alarm", "anomaly": good}]
    examples, problems = label_models.examples_from_payloads(payloads)
    assert [e.label for e in examples] == ["tether_snag", "tether_snag"]
    assert len(problems) == 2 and problems[0].startswith("case old") and "case bad" in problems[1]
    assert all(math.isfinite(v) for e in examples for v in e.cues.values())


def test_the_models_travel_in_memorys_reply() -> None:
    model = LabelModel(label="tether_snag", cases=2, weights={"heading": 0.5})
    reply = encode(SearchResult(models=[model]))
    assert label_models.from_replies([b"not msgpack", reply]) == [model]
    assert label_models.from_replies([]) == []


def test_the_fit_reads_the_latest_cases_of_each_cause() -> None:
    def example(label: str) -> label_models.Example:
        return label_models.Example(label, {"heading": 1.0})

    dated = [(5.0, example("a")), (1.0, example("a")), (3.0, example("b")), (4.0, example("a")), (2.0, example("b"))]
    kept = label_models.latest(dated, per_cause=2)
    assert [e.label for e in kept] == ["b", "b", "a", "a"]  # a's oldest (t=1) left out; oldest first
    assert label_models.latest(dated, per_cause=5) == [e for _, e in sorted(dated, key=lambda d: d[0])]


MAG = "EKF3 IMU0 ground mag anomaly, yaw re-aligned"


def stored_case(case_id: str, label: str, window_cues: object = None) -> dict[str, object]:
    """A case as memory stores it: the anomaly without its window, and (if given) the window cues read from it."""
    anomaly = to_builtins(build(TYPICAL["magnetic_interference"], statustext=MAG))
    anomaly.pop("window_real")
    payload: dict[str, object] = {"case_id": case_id, "label": label, "anomaly": anomaly}
    if window_cues is not None:
        payload["window_cues"] = window_cues
    return payload


def test_a_stored_case_teaches_the_cues_of_its_window_and_an_older_one_reads_as_before() -> None:
    whole = build(TYPICAL["magnetic_interference"], statustext=MAG)
    assert reasoning.cues(whole)["mag_statustext"] == 1.0
    from aura.reasoning.stored_cues import read_window

    kept = read_window(whole)
    assert kept is not None
    examples, problems = label_models.examples_from_payloads([stored_case("new", "compass_cable", kept),
                                                              stored_case("old", "compass_cable")])
    assert not problems
    assert examples[0].cues["mag_statustext"] == 1.0  # read from the window when the case was distilled
    assert examples[1].cues["mag_statustext"] == 0.0  # a case from before: its window is gone, as before
    assert {k: v for k, v in examples[0].cues.items() if k != "mag_statustext"} == {
        k: v for k, v in examples[1].cues.items() if k != "mag_statustext"}


def test_window_cues_that_are_not_finite_or_not_cues_are_left_out_with_a_reason() -> None:
    odd = {"mag_statustext": math.nan, "thrust_line": "high", "lift_against": 0.5, "heading": 1.0,
           "thrust_beyond": 3.0, "heading_off_gyro": True}
    examples, problems = label_models.examples_from_payloads([stored_case("odd", "compass_cable", odd),
                                                              stored_case("list", "compass_cable", [1.0])])
    assert len(examples) == 2  # nothing lost: each case still teaches what it can
    assert examples[0].cues["lift_against"] == 0.5
    assert examples[0].cues["mag_statustext"] == 0.0 and examples[0].cues["heading_off_gyro"] == 0.0
    assert all(math.isfinite(v) and 0.0 <= v <= 1.0 for e in examples for v in e.cues.values())
    assert len(problems) == 6 and all(p.startswith(("case odd", "case list")) for p in problems)
    assert any("'mag_statustext'" in p and "nan" in p for p in problems)
    assert any("not a table" in p for p in problems)


def test_the_fit_learns_a_taught_cause_from_its_window_cues() -> None:
    whole = build(TYPICAL["magnetic_interference"], statustext=MAG)
    from aura.reasoning.stored_cues import read_window

    taught = [stored_case(f"c{i}", "compass_cable", read_window(whole)) for i in range(3)]
    others = [stored_case(f"o{i}", "magnetic_interference", {"mag_statustext": 0.0}) for i in range(3)]
    examples, _ = label_models.examples_from_payloads([*taught, *others])
    models = {m.label: m for m in label_models.fit(examples, TAXONOMY)}
    assert models["compass_cable"].weights.get("mag_statustext", 0.0) > 0.5
    old, _ = label_models.examples_from_payloads([stored_case(f"c{i}", "compass_cable") for i in range(3)])
    before = {m.label: m for m in label_models.fit(old, TAXONOMY)}
    assert "mag_statustext" not in before["compass_cable"].weights  # what a windowless case could not teach


def test_a_taught_cause_is_fitted_against_the_described_causes_patterns_as_the_rules_use_them(
        monkeypatch: pytest.MonkeyPatch) -> None:
    # the rules take no lift of a described cause (CATALOGUED), so the taught cause's model alone must outscore them
    cases = [example("ballast_weight_lost", "buoyancy_loss", s) for s in (1, 2)]
    anomaly = build(jittered(TYPICAL["buoyancy_loss"], random.Random(9)))

    def belief(alone: bool) -> float:
        monkeypatch.setattr(label_models, "ALONE", label_models.ALONE if alone else 2.0)  # 2: no cases agree so well
        models = label_models.fit(cases, TAXONOMY)
        ranked = reasoning.rank(anomaly, label_models.with_learned(TAXONOMY, models), models=models)
        assert any(m.label == "buoyancy_loss" and m.weights for m in models)  # the described cause still reported
        return reasoning.belief_of(ranked)["ballast_weight_lost"]

    assert belief(True) > belief(False) + 0.1


def test_a_taught_cause_met_as_a_different_signature_each_time_is_not_read_into_another_causes_anomaly(
        monkeypatch: pytest.MonkeyPatch) -> None:
    # a thruster spinning backwards looks like a snag, a payload shift, a dead thruster: its cases do not agree
    cases = [example("thruster_spinning_backwards", p, i)
             for i, p in enumerate(("tether_snag", "payload_shift", "thruster_failure"))]
    anomaly = build(jittered(TYPICAL["payload_shift"], random.Random(9)))

    def belief(guarded: bool) -> dict[str, float]:
        if not guarded:  # every cause fitted alone and held in full, however its cases disagree
            monkeypatch.setattr(label_models, "ALONE", -1.0)
            monkeypatch.setattr(label_models, "AGREE", (-2.0, -1.0))
        models = label_models.fit(cases, TAXONOMY)
        return reasoning.belief_of(reasoning.rank(anomaly, label_models.with_learned(TAXONOMY, models), models=models))

    assert belief(True)["payload_shift"] > 0.9
    assert belief(False)["payload_shift"] < 0.5  # unguarded, it would take the payload shift's lead
