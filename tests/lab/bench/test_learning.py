"""`aura bench learning`: the season it flies and how it scores the curve and the harm."""

from collections import Counter

import pytest

from aura.common.taxonomy import load_taxonomy
from aura.lab.bench.learning import NEAR, OUTSIDE, Dive, _anomaly, nearest_own, season, summary
from aura.lab.bench.paper import Outcome
from aura.lab.topside import Recorder
from aura.sim.faults import OUTSIDE_TAXONOMY, parse_fault


def test_a_season_meets_every_cause_anew_each_time_and_two_outside_the_taxonomy() -> None:
    specs = season(1000, 4)
    assert specs != season(7, 4)  # development seasons are other dives
    by_cause: dict[str, list[tuple[str, str]]] = {}
    for spec in specs:
        parse_fault(spec.fault)
        by_cause.setdefault(spec.label, []).append((spec.profile, spec.fault))
    taxonomy = load_taxonomy()
    assert set(taxonomy.faults) | OUTSIDE_TAXONOMY <= set(by_cause)
    assert len(OUTSIDE) >= 2 and set(OUTSIDE) == OUTSIDE_TAXONOMY
    for met in by_cause.values():
        assert len(met) == 4
        assert len({p for p, _ in met}) == 4 and len({f for _, f in met}) == 4  # no profile or fault met twice
    outside = [s for s in specs if s.label in OUTSIDE_TAXONOMY]
    assert all(s.truth and s.description and s.true_cause() not in taxonomy.faults for s in outside)
    assert Counter(s.true_cause() for s in specs).most_common(1)[0][1] == 4


def test_the_curve_counts_raised_runs_by_encounter_and_harm_against_the_empty_memory() -> None:
    spec = season(3, 1, ("water_current",))[0]

    def outcome(css: int, turns: int, detected: bool = True) -> Outcome:
        return Outcome(spec, "first", detected=detected, css_agent_a=css, turns=turns, confirmed=spec.true_cause())

    dives = [Dive(spec, 1, outcome(4, 2), outcome(4, 2)), Dive(spec, 2, outcome(5, 1), outcome(4, 2)),
             Dive(spec, 3, outcome(3, 3), outcome(5, 1)), Dive(spec, 4, outcome(1, 10, False), outcome(1, 10, False)),
             Dive(spec, 5, outcome(5, 1), outcome(5, 1))]
    result = summary(dives)
    curve = result["by_encounter"]
    assert curve["1"] == {"css": 4.0, "turns": 2.0, "css_empty": 4.0, "turns_empty": 2.0, "n": 1}
    assert curve["2"]["css"] == 5.0 and curve["3"]["turns"] == 3.0
    assert curve["later"]["n"] == 1  # the 4th was never raised: apart, not a failed dialog
    assert result["undetected"] == [f"{spec.fault} ({spec.profile})"]
    assert result["harm_rate"] == 0.25 and len(result["harmed"]) == 1
    assert result["from_second"] == {"css": 4.333, "turns": 1.667, "n": 3}


def test_a_run_is_placed_by_what_memory_held_of_its_cause_and_the_points_it_lost_are_summed() -> None:
    from aura.lab.calibrate.alike import stored
    from aura.lab.fakes.samples import TYPICAL, build

    current, magnetic = build(TYPICAL["water_current"]), build(TYPICAL["magnetic_interference"])
    taught = [("magnetic_interference", stored(magnetic)), ("water_current", stored(current))]
    twin = nearest_own(current, "water_current", taught)
    assert twin is not None and twin[0] == pytest.approx(1.0, abs=1e-3) and 0.0 < twin[1] <= 1.0
    far = nearest_own(magnetic, "water_current", taught)  # the only current case, not alike at all
    assert far is not None and far[0] < NEAR
    assert nearest_own(current, "buoyancy_loss", taught) is None and nearest_own(None, "water_current", taught) is None

    recorder = Recorder()
    recorder.put("aura/telemetry/real", magnetic)
    recorder.put("aura/anomaly", current)
    assert _anomaly(recorder) == current and _anomaly(Recorder()) is None

    spec = season(3, 1, ("water_current",))[0]

    def outcome(css: int, turns: int) -> Outcome:
        return Outcome(spec, "first", detected=True, css_agent_a=css, turns=turns, confirmed=spec.true_cause())

    dives = [Dive(spec, 1, outcome(2, 3), outcome(2, 3)), Dive(spec, 2, outcome(1, 4), outcome(1, 4)),
             Dive(spec, 2, outcome(4, 2), outcome(4, 2), far), Dive(spec, 3, outcome(5, 1), outcome(5, 1), twin),
             Dive(spec, 3, outcome(3, 1), outcome(3, 1), twin)]
    assert [d.loss for d in dives] == ["no_case", "no_case", "far", "near", "near"]
    lost = summary(dives)["lost"]  # the 1st encounter is not counted: memory could not have held its cause
    assert lost == {"no_case": {"runs": 1, "css_lost": 4, "extra_turns": 3},
                    "far": {"runs": 1, "css_lost": 1, "extra_turns": 1},
                    "near": {"runs": 1, "css_lost": 2, "extra_turns": 0}}
    assert summary(dives)["runs"][2]["own_case"] == far


def test_what_the_pilot_finds_under_a_cause_outside_the_taxonomy_is_a_finding_of_a_catalogue_check() -> None:
    taxonomy = load_taxonomy()
    for outside in OUTSIDE.values():
        assert outside.findings, f"{outside.truth}: the scripted pilot finds nothing that tells it"
        for check_id, value in outside.findings:
            check = taxonomy.check(check_id)
            assert value in check.answers and value != check.normal
    # a reversed thruster shows in the motor test, the check a pilot runs for it
    assert dict(OUTSIDE["thruster_reversed"].findings) == {"motor_test": "one_reversed"}
