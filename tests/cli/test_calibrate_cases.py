"""`aura calibrate-cases`: memories drawn, causes taught, and how much a past case counts scored both ways."""

import random

import msgspec
import pytest
from typer.testing import CliRunner

from aura.app import app
from aura.calibrate_cases import Trial, memories, report, taught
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
    assert "lowest log loss over both: case_weight" in out


def test_the_command_wants_two_different_seeds() -> None:
    result = CliRunner().invoke(app, ["calibrate-cases", "--seed", "11", "--check-seed", "11"])
    assert result.exit_code != 0
    assert "must differ" in result.output
