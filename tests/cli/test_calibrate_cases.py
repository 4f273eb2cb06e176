"""`aura calibrate-cases`: memories drawn, causes taught, and how much a past case counts scored both ways."""

import random

import msgspec
import pytest
from typer.testing import CliRunner

from aura.app import app
from aura.calibrate_cases import Score, Trial, mean, memories, report, suggest, taught
from aura.common import reasoning
from aura.common.samples import TYPICAL, build
from aura.common.schemas import Anomaly
from aura.common.taxonomy import load_taxonomy

TAXONOMY = load_taxonomy()
NO_MEMORY = msgspec.structs.replace(reasoning.DEFAULT_WEIGHTS, case_weight=0.0, min_case_score=1.1)


def typical_sets() -> dict[int, list[tuple[str, Anomaly]]]:
    """Two 'seeds' of the typical anomalies: with Agent A's shares of MD², and with the deviations alone."""
    return {seed: [(label, build(rows, shares=seed == 1)) for label, rows in TYPICAL.items()] for seed in (1, 2)}


def test_memories_are_the_whole_of_it_or_draws_of_distinct_cases() -> None:
    drawn = memories(10, (None, 3, 20), 4, random.Random(0))
    assert drawn[0] == list(range(10))
    assert [len(m) for m in drawn[1:5]] == [3] * 4
    assert all(len(set(m)) == 3 for m in drawn[1:5])
    assert drawn[5] == list(range(10))  # a size beyond the memory is the whole of it
    assert memories(10, (3,), 4, random.Random(0)) == memories(10, (3,), 4, random.Random(0))


def test_a_taught_cause_has_no_pattern_and_no_checks_of_its_own() -> None:
    lacking = taught(TAXONOMY, "water_current")
    assert lacking.faults["water_current"].learned
    assert lacking.faults["water_current"].cues == {}
    assert reasoning.indifferent("water_current", lacking)
    assert set(lacking.faults) == set(TAXONOMY.faults)


def test_a_taught_cause_is_named_only_from_memory() -> None:
    trial = Trial.of(typical_sets(), random.Random(0), sizes=(None,))
    without = trial.score_taught(TAXONOMY, NO_MEMORY)
    present = trial.score_taught(TAXONOMY, reasoning.DEFAULT_WEIGHTS)
    assert without.confident_right == 0.0
    assert present.top1 > without.top1
    assert present.log_loss < without.log_loss


def test_cases_below_the_ramp_count_for_nothing() -> None:
    trial = Trial.of(typical_sets(), random.Random(0), sizes=(None,))
    never = msgspec.structs.replace(reasoning.DEFAULT_WEIGHTS, case_ramp=(1.0, 1.01))
    ramped = trial.score_taught(TAXONOMY, never)
    assert ramped.top1 < trial.score_taught(TAXONOMY, reasoning.DEFAULT_WEIGHTS).top1
    with pytest.raises(ValueError, match="two seeds"):
        Trial.of({1: typical_sets()[1]}, random.Random(0))


def test_the_report_scores_the_present_weights_and_names_a_point_of_the_grid(
        capsys: pytest.CaptureFixture[str]) -> None:
    report(typical_sets(), random.Random(0))
    out = capsys.readouterr().out
    assert "no memory" in out
    assert f"present {reasoning.DEFAULT_WEIGHTS.case_weight:g}" in out
    assert "suggested: case_weight" in out or "no point keeps" in out


def test_the_suggestion_gives_up_no_recognition_for_a_lower_loss() -> None:
    present = (Score(0.45, 0.87, 0.77, 0.04), Score(3.4, 0.33, 0.22, 0.22))
    grid = {
        (2.0, 0.9, 1.0): (Score(0.27, 0.92, 0.77, 0.01), Score(3.2, 0.18, 0.01, 0.13)),  # lowest loss, names little
        (4.0, 0.85, 0.9): (Score(0.33, 0.90, 0.80, 0.02), Score(3.1, 0.29, 0.22, 0.15)),
        (5.0, 0.8, 0.9): (Score(0.37, 0.89, 0.80, 0.03), Score(3.1, 0.31, 0.25, 0.15)),
    }
    both = {p: (k, t, mean([k, t])) for p, (k, t) in grid.items()}
    assert suggest(both, present) == (4.0, 0.85, 0.9)
    assert suggest({(2.0, 0.9, 1.0): both[2.0, 0.9, 1.0]}, present) is None


def test_the_command_wants_two_different_seeds() -> None:
    result = CliRunner().invoke(app, ["calibrate-cases", "--seed", "11", "--check-seed", "11"])
    assert result.exit_code != 0
    assert "must differ" in result.output
