"""`aura calibrate-cues`: the spread's seeds, the fit on a tiny spread, and faults.toml rewritten in place."""

from pathlib import Path
from typing import Any

import msgspec
import pytest
from typer.testing import CliRunner

from aura import reasoning
from aura.app import app
from aura.calibrate import BENCH_SEED_BASE
from aura.common.taxonomy import load_taxonomy
from aura.lab.calibrate import cues as calibrate_cues
from aura.lab.calibrate.cues import (
    SPREAD,
    faults_file,
    fit,
    fit_cue_weights,
    fit_scale,
    log_loss,
    rewrite_cues,
    simulate,
    spread_runs,
    typical_examples,
    weights_in,
    with_cues,
)
from aura.lab.fakes.samples import TYPICAL, build

TAXONOMY = load_taxonomy()


def test_the_spread_covers_every_fault_on_seeds_of_its_own() -> None:
    assert set(SPREAD) == set(TAXONOMY.faults)
    fitted, checked = spread_runs(11), spread_runs(12)
    assert len(fitted) == len(checked) == sum(len(specs) for specs in SPREAD.values())
    assert {r.spec for r in fitted} == {r.spec for r in checked}
    assert not {r.seed for r in fitted} & {r.seed for r in checked}
    assert max(r.seed for r in (*fitted, *checked)) < BENCH_SEED_BASE
    assert spread_runs(11) == fitted  # the seed alone decides every run
    with pytest.raises(ValueError, match="below"):
        spread_runs(BENCH_SEED_BASE // 1000)


def test_written_weights_read_back_and_every_other_line_stays() -> None:
    samples = typical_examples()
    result = fit(TAXONOMY, [], samples, samples)
    text = faults_file().read_text(encoding="utf-8")
    updated = rewrite_cues(text, result.weights)
    assert weights_in(updated) == result.weights != weights_in(text)
    kept = [line for line in text.splitlines() if not line.startswith("cues = ")]
    assert [line for line in updated.splitlines() if not line.startswith("cues = ")] == kept
    assert result.samples_first == (len(TAXONOMY.faults) * 2, len(TAXONOMY.faults) * 2)


def test_write_rewrites_the_file_when_the_check_seed_is_no_worse(monkeypatch: pytest.MonkeyPatch,
                                                                 tmp_path: Path) -> None:
    target = tmp_path / "faults.toml"
    target.write_text(faults_file().read_text(encoding="utf-8"), encoding="utf-8")
    monkeypatch.setattr(calibrate_cues, "faults_file", lambda: target)

    def samples_instead(runs: Any, jobs: int, label: str) -> list[tuple[str, Any]]:
        return typical_examples()  # no simulation: the command's wiring alone

    monkeypatch.setattr(calibrate_cues, "simulate", samples_instead)
    result = CliRunner().invoke(app, ["calibrate-cues", "--write", "--jobs", "1"])
    assert result.exit_code == 0, result.output
    assert "top-1" in result.output and f"wrote {target}" in result.output
    samples = typical_examples()
    assert weights_in(target.read_text(encoding="utf-8")) == fit(TAXONOMY, samples, samples, samples).weights


def test_the_scale_makes_a_too_timid_taxonomy_as_confident_as_it_is_right() -> None:
    samples = typical_examples()
    present = {label: dict(f.cues) for label, f in TAXONOMY.faults.items()}
    shrunk = calibrate_cues.scaled(present, 0.3)
    timid = with_cues(TAXONOMY, shrunk)  # the same ranking, much less belief in it
    result = fit_scale(timid, samples, samples)
    assert result.factor > 1.0 and result.weights == calibrate_cues.scaled(shrunk, result.factor)
    assert result.loss_after < result.loss_before == pytest.approx(log_loss(samples, timid))
    assert result.top1_after == result.top1_before  # one factor for all reorders nothing but `unknown`


def test_scale_only_writes_only_when_the_check_seed_gains(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    target = tmp_path / "faults.toml"
    original = faults_file().read_text(encoding="utf-8")
    target.write_text(original, encoding="utf-8")
    monkeypatch.setattr(calibrate_cues, "faults_file", lambda: target)
    monkeypatch.setattr(calibrate_cues, "simulate", lambda runs, jobs, label: typical_examples())
    samples = typical_examples()
    expected = fit_scale(TAXONOMY, samples, samples)
    result = CliRunner().invoke(app, ["calibrate-cues", "--scale-only", "--write", "--jobs", "1"])
    assert f"every cue weight x {expected.factor:g}" in result.output
    gains = expected.loss_after < expected.loss_before and expected.top1_after >= expected.top1_before
    assert result.exit_code == (0 if gains else 1), result.output
    assert weights_in(target.read_text(encoding="utf-8")) == (expected.weights if gains else weights_in(original))


@pytest.mark.slow
def test_on_a_tiny_spread_the_fit_raises_the_check_seeds_top1() -> None:
    labels = ["magnetic_interference", "depth_sensor_drift"]
    fitted_on = simulate(spread_runs(11, labels, per_fault=2), 1, "seed 11")
    checked_on = simulate(spread_runs(12, labels, per_fault=2), 1, "seed 12")
    assert fitted_on and checked_on and {label for label, _ in fitted_on} <= set(labels)
    # a taxonomy that has not learnt these two yet: their patterns weigh nothing
    unlearnt = with_cues(TAXONOMY, {label: {} for label in labels})
    result = fit(unlearnt, fitted_on, checked_on, typical_examples(labels))
    assert result.before == 0.0 and result.after > 0.5
    assert result.samples_first == (4, 4)


def test_fitted_weights_rank_their_examples_and_stay_readable() -> None:
    examples = [(label, build(rows, shares=sh)) for label, rows in TYPICAL.items() for sh in (True, False)]
    fitted = fit_cue_weights(examples, TAXONOMY)
    assert set(fitted) == set(TAXONOMY.faults)
    refit = TAXONOMY.__class__({label: msgspec.structs.replace(f, cues=fitted[label])
                                for label, f in TAXONOMY.faults.items()}, TAXONOMY.checks)
    for label, anomaly in examples:
        assert reasoning.rank(anomaly, refit)[0].label == label
    weights = [w for table in fitted.values() for w in table.values()]
    assert all(abs(w) >= 0.3 and round(w, 1) == w for w in weights)


def test_a_strong_pull_keeps_the_hand_set_weights() -> None:
    examples = [("water_current", build(TYPICAL["tether_snag"]))]  # a deliberately wrong label
    fitted = fit_cue_weights(examples, TAXONOMY, pull=100.0, keep=0.0)
    for label, fault in TAXONOMY.faults.items():
        for cue, w in fault.cues.items():
            assert fitted[label][cue] == pytest.approx(w, abs=0.11)
    with pytest.raises(ValueError, match="no example"):
        fit_cue_weights([("gremlins", examples[0][1])], TAXONOMY)


def test_the_ceiling_fits_a_taxonomy_that_knows_nothing_and_writes_nothing(monkeypatch: pytest.MonkeyPatch,
                                                                          tmp_path: Path) -> None:
    samples = typical_examples()
    # with every pattern blank, only the fit can name a cause: at almost no pull it names its own examples
    blank = with_cues(TAXONOMY, {label: {} for label in TAXONOMY.faults})
    points = calibrate_cues.ceiling(blank, samples, samples, [], pulls=(1e-4, 10.0))
    assert [p.pull for p in points] == [1e-4, 10.0]
    assert points[0].top1_fitted == points[0].top1_checked > 0.9
    assert points[1].top1_fitted < points[0].top1_fitted  # pulled hard toward nothing, it names less
    assert calibrate_cues.css_bound(1.0) == 5.0 and calibrate_cues.css_bound(0.0) == 2.0
    with pytest.raises(ValueError, match="anomalies"):
        calibrate_cues.ceiling(blank, samples, [], [])
    target = tmp_path / "faults.toml"
    original = faults_file().read_text(encoding="utf-8")
    target.write_text(original, encoding="utf-8")
    monkeypatch.setattr(calibrate_cues, "faults_file", lambda: target)
    monkeypatch.setattr(calibrate_cues, "simulate", lambda runs, jobs, label: samples)
    result = CliRunner().invoke(app, ["calibrate-cues", "--ceiling", "--jobs", "1"])
    assert result.exit_code == 0, result.output
    assert result.output.count("pull ") == len(calibrate_cues.CEILING_PULLS) and "scores at most" in result.output
    assert target.read_text(encoding="utf-8") == original


def test_a_real_autopilots_recordings_join_the_fit_and_a_missing_folder_is_said(monkeypatch: pytest.MonkeyPatch,
                                                                              tmp_path: Path) -> None:
    from aura.lab.bench import logs

    samples = typical_examples()
    monkeypatch.setattr(calibrate_cues, "simulate", lambda runs, jobs, label: samples)
    missing = CliRunner().invoke(app, ["calibrate-cues", "--recordings", str(tmp_path / "nowhere"), "--jobs", "1"])
    assert missing.exit_code == 2 and "no such folder" in missing.output
    recorded = samples[:4]
    monkeypatch.setattr(logs, "caught_anomalies", lambda folder, commissioner: recorded)
    out = tmp_path / "faults.toml"
    result = CliRunner().invoke(app, ["calibrate-cues", "--recordings", str(tmp_path), "--out", str(out),
                                      "--jobs", "1"])
    assert result.exit_code == 0, result.output
    assert "the recordings' 4 anomalies" in result.output
    # they count RECORDING_REPEATS times among the simulated runs
    expected = fit(TAXONOMY, [*samples, *recorded * calibrate_cues.RECORDING_REPEATS], samples, samples)
    assert weights_in(out.read_text(encoding="utf-8")) == expected.weights
