"""`aura calibrate-cases`: memories drawn, causes taught, and how much a past case counts scored both ways."""

import random
from pathlib import Path

import msgspec
import pytest
from typer.testing import CliRunner

from aura import reasoning
from aura.app import app
from aura.common.schemas import Anomaly, to_builtins
from aura.common.taxonomy import load_taxonomy
from aura.lab.calibrate.cases import Score, Trial, cases_in, mean, memories, report, suggest, taught
from aura.lab.fakes.samples import TYPICAL, build
from aura.services.memory.transfer import export_line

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
    trial = Trial.across(typical_sets(), random.Random(0), sizes=(None,))
    without = trial.score_taught(TAXONOMY, NO_MEMORY)
    present = trial.score_taught(TAXONOMY, reasoning.DEFAULT_WEIGHTS)
    assert without.confident_right == 0.0
    assert present.top1 > without.top1
    assert present.log_loss < without.log_loss


def test_cases_below_the_ramp_count_for_nothing() -> None:
    trial = Trial.across(typical_sets(), random.Random(0), sizes=(None,))
    never = msgspec.structs.replace(reasoning.DEFAULT_WEIGHTS, case_ramp=(1.0, 1.01))
    ramped = trial.score_taught(TAXONOMY, never)
    assert ramped.top1 < trial.score_taught(TAXONOMY, reasoning.DEFAULT_WEIGHTS).top1
    with pytest.raises(ValueError, match="two seeds"):
        Trial.across({1: typical_sets()[1]}, random.Random(0))


def test_the_report_scores_the_present_weights_and_names_a_point_of_the_grid(
        capsys: pytest.CaptureFixture[str]) -> None:
    report(Trial.across(typical_sets(), random.Random(0)), "the other seed")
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


def export_of(labelled: list[tuple[str, Anomaly]]) -> str:
    """An `aura memory export` of these confirmed cases."""
    return "".join(export_line(f"case-{i}", {"case_id": f"case-{i}", "label": label, "lesson": f"it was {label}",
                                             "anomaly": to_builtins(anomaly)}) + "\n"
                   for i, (label, anomaly) in enumerate(labelled))


def test_leaving_one_out_never_retrieves_the_query_itself() -> None:
    once = typical_sets()[1]  # one case per cause: with itself left out, no case can name a taught cause
    alone = Trial.leave_one_out(once, random.Random(0), sizes=(None,)).score_taught(TAXONOMY, reasoning.DEFAULT_WEIGHTS)
    with_itself = Trial.across({1: once, 2: once}, random.Random(0), sizes=(None,)).score_taught(
        TAXONOMY, reasoning.DEFAULT_WEIGHTS)
    assert alone is not None and with_itself is not None
    assert alone.top1 == 0.0 < with_itself.top1
    with pytest.raises(ValueError, match="two cases"):
        Trial.leave_one_out(once[:1], random.Random(0))


def test_an_export_is_read_back_as_labelled_anomalies_and_bad_lines_are_named() -> None:
    labelled = typical_sets()[1][:3]
    found, problems = cases_in(export_of(labelled) + "not json\n")
    assert [label for label, _ in found] == [label for label, _ in labelled]
    assert found[0][1].signature == labelled[0][1].signature
    assert len(problems) == 1 and problems[0].startswith("4:")


def test_the_command_scores_a_memorys_own_cases(tmp_path: Path) -> None:
    labelled = [*typical_sets()[1], *typical_sets()[2], ("camera_tube_flooded", typical_sets()[1][0][1])]
    export = tmp_path / "cases.jsonl"
    export.write_text(export_of(labelled) + "{}\n", encoding="utf-8")
    result = CliRunner().invoke(app, ["calibrate-cases", "--cases", str(export)])
    assert result.exit_code == 0, result.output
    assert f"{len(labelled)} anomalies" in result.output
    assert "suggested: case_weight" in result.output or "no point keeps" in result.output
    assert "(skipped)" in result.output  # the line that is no case


def test_an_export_of_taught_causes_only_is_scored_without_the_taught_half(tmp_path: Path) -> None:
    anomaly = typical_sets()[1][0][1]
    export = tmp_path / "cases.jsonl"
    export.write_text(export_of([("camera_tube_flooded", anomaly), ("camera_tube_flooded", anomaly)]), encoding="utf-8")
    result = CliRunner().invoke(app, ["calibrate-cases", "--cases", str(export)])
    assert result.exit_code == 0, result.output
    assert "top-1 " in result.output and " | - | " in result.output  # no catalogued case: no taught half


def test_an_export_too_small_to_leave_one_out_is_refused_and_says_what_it_skipped(tmp_path: Path) -> None:
    export = tmp_path / "cases.jsonl"
    export.write_text(export_of(typical_sets()[1][:1]) + "not json\n", encoding="utf-8")
    result = CliRunner().invoke(app, ["calibrate-cases", "--cases", str(export)])
    assert result.exit_code == 1
    assert "at least two cases" in result.output
    assert ":2: not a case" in result.output
    export.write_bytes(b"\xff\xfe not text")
    unreadable = CliRunner().invoke(app, ["calibrate-cases", "--cases", str(export)])
    assert unreadable.exit_code == 1 and "cannot read" in unreadable.output
