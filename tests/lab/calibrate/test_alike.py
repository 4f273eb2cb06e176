"""`aura calibrate-alike`: what a similarity means, fitted per case label, written as a data file it can read."""

import random

import pytest

from aura.lab.calibrate.alike import Pair, fit, lookalikes, pairs, report, to_toml
from aura.lab.fakes.samples import TYPICAL, build, jittered
from aura.reasoning import alike


def synthetic(seed: int = 0) -> list[Pair]:
    """A magnetic bias's near neighbours are magnetic biases; a snag's are snags or currents, half and half."""
    rng = random.Random(seed)
    out = []
    for _ in range(200):
        s = rng.uniform(0.6, 1.0)
        out.append(Pair("magnetic_interference" if s > 0.75 else "depth_sensor_drift", "magnetic_interference",
                        s, s))
        out.append(Pair(rng.choice(("tether_snag", "water_current")) if s > 0.75 else "payload_shift",
                        "tether_snag", s, s))
    return out


def test_a_label_whose_near_neighbours_are_often_another_cause_means_less_at_the_same_similarity() -> None:
    fitted = fit(synthetic(), fitted_on="synthetic")
    assert alike.probability(0.95, 0.95, "magnetic_interference", fitted) > 0.8
    assert 0.2 < alike.probability(0.95, 0.95, "tether_snag", fitted) < 0.7
    assert fitted.lookalikes["tether_snag"]["water_current"] == pytest.approx(0.5, abs=0.15)
    assert "magnetic_interference" not in fitted.lookalikes
    held_out = report(fitted, synthetic(1))
    assert held_out["per label"].log_loss < held_out["raw similarity"].log_loss
    assert alike.parse(to_toml(fitted)) == fitted  # what it writes is what it reads


def test_no_pair_alike_enough_is_a_clear_error() -> None:
    with pytest.raises(ValueError, match="no pair"):
        fit([])
    assert lookalikes([]) == {}


def test_pairs_are_the_anomalies_against_the_cases_as_memory_stores_them() -> None:
    queries = [(label, build(jittered(TYPICAL[label], random.Random(1)))) for label in ("tether_snag", "buoyancy_loss")]
    memory = [(label, build(TYPICAL[label])) for label in ("tether_snag", "buoyancy_loss")]
    found = pairs(queries, memory, relevant=0.0)
    assert len(found) == 4
    assert all(0.0 <= p.where <= 1.0 and 0.0 <= p.shown <= 1.0 for p in found)
    same = [p.raw for p in found if p.same]
    other = [p.raw for p in found if not p.same]
    assert min(same) > max(other)


def test_the_command_wants_three_different_development_seeds() -> None:
    from typer.testing import CliRunner

    from aura.app import app

    same = CliRunner().invoke(app, ["calibrate-alike", "--seed", "11", "--other-seed", "11"])
    assert same.exit_code != 0 and "must differ" in same.output
    bench = CliRunner().invoke(app, ["calibrate-alike", "--seed", "1000", "--other-seed", "12", "--check-seed", "13"])
    assert bench.exit_code != 0 and "below" in bench.output
