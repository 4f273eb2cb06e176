"""aura.common.taxonomy: the fault classes and the check catalogue hold together and meet issue 2's floor."""

import re
import tomllib
from importlib.resources import files

import msgspec
import pytest

from aura.common.channels import CHANNELS
from aura.common.schemas import Hypothesis
from aura.common.taxonomy import PAPER_CLASSES, UNKNOWN, Check, Taxonomy, load_taxonomy


@pytest.fixture(scope="module")
def taxonomy() -> Taxonomy:
    return load_taxonomy()


def test_the_data_files_are_the_ones_loaded(taxonomy: Taxonomy) -> None:
    data = files("aura.common") / "data"
    faults = tomllib.loads((data / "faults.toml").read_text(encoding="utf-8"))["fault"]
    checks = tomllib.loads((data / "checks.toml").read_text(encoding="utf-8"))["check"]
    assert [f["label"] for f in faults] == list(taxonomy.labels)
    assert [c["id"] for c in checks] == list(taxonomy.checks)
    assert len(set(taxonomy.labels)) == len(faults)
    assert len(set(taxonomy.checks)) == len(checks)


def test_the_papers_three_classes() -> None:
    assert set(PAPER_CLASSES) == {"thruster_disturbance", "rotational_motion", "vertical_motion"}


def test_every_fault_names_a_paper_class_and_each_class_has_faults(taxonomy: Taxonomy) -> None:
    for fault in taxonomy.faults.values():
        assert fault.paper_class in PAPER_CLASSES, fault.label
        assert not fault.learned
    assert {f.paper_class for f in taxonomy.faults.values()} == set(PAPER_CLASSES)


def test_the_papers_examples_are_in_the_taxonomy(taxonomy: Taxonomy) -> None:
    assert taxonomy.fault("tether_snag").paper_class == "thruster_disturbance"
    assert taxonomy.fault("payload_shift").paper_class == "rotational_motion"
    assert taxonomy.fault("magnetic_interference").paper_class == "rotational_motion"


# Issue 2 item 3: the smallest magnitudes the detector must catch.
MINIMUM = [
    ("thruster_failure", "efficiency", 0.0, "fraction"),
    ("thruster_degradation", "efficiency", 0.5, "fraction"),
    ("tether_snag", "force", 20.0, "N"),
    ("payload_shift", "angle", 10.0, "deg"),
    ("magnetic_interference", "bias", 20.0, "deg"),
    ("buoyancy_loss", "mass", 0.3, "kg"),
    ("depth_sensor_drift", "rate", 0.05, "m/s"),
    ("entanglement_drag", "factor", 1.5, "drag"),
    ("water_current", "speed", 0.2, "m/s"),
]


@pytest.mark.parametrize(("label", "param", "value", "unit"), MINIMUM, ids=[m[0] for m in MINIMUM])
def test_minimum_magnitudes_of_issue_2(taxonomy: Taxonomy, label: str, param: str, value: float, unit: str) -> None:
    fault = taxonomy.fault(label)
    assert fault.min_magnitude is not None
    assert fault.min_magnitude.param == param
    assert fault.min_magnitude.value == pytest.approx(value)
    assert unit in fault.min_magnitude.unit
    assert fault.example.split(":")[0] == label


def test_every_shipped_fault_has_what_the_design_lists(taxonomy: Taxonomy) -> None:
    for fault in taxonomy.faults.values():
        assert fault.title and fault.description and fault.pattern, fault.label
        assert fault.min_magnitude is not None, fault.label
        assert fault.confirm and fault.rule_out, fault.label
        assert fault.sources and all(s.strip() for s in fault.sources), fault.label


def test_labels_are_valid_payload_labels(taxonomy: Taxonomy) -> None:
    for label in (*taxonomy.labels, UNKNOWN):
        Hypothesis(label=label, probability=0.5)
        msgspec.convert({"label": label, "probability": 0.5}, Hypothesis)
    assert UNKNOWN not in taxonomy.faults


def test_every_channel_a_fault_names_exists(taxonomy: Taxonomy) -> None:
    known = set(CHANNELS) | {"servo_horizontal", "servo_vertical"}
    for fault in taxonomy.faults.values():
        assert set(fault.channels) <= known, fault.label


def test_every_check_a_fault_names_exists_and_tells_it_apart(taxonomy: Taxonomy) -> None:
    for fault in taxonomy.faults.values():
        for check_id in (*fault.confirm, *fault.rule_out):
            assert check_id in taxonomy.checks, f"{fault.label} names {check_id}"
            check = taxonomy.check(check_id)
            # A check that confirms or rules out a cause answers differently when the cause is present.
            assert check.expected_answer(fault.label) != check.normal, f"{check_id} for {fault.label}"


def test_every_check_is_well_formed(taxonomy: Taxonomy) -> None:
    for check in taxonomy.checks.values():
        assert re.fullmatch(r"[a-z][a-z0-9_]*", check.id)
        assert check.title and check.ask
        assert len(check.answers) >= 2 and len(set(check.answers)) == len(check.answers), check.id
        assert check.normal in check.answers
        assert check.answers[0] == check.normal, check.id
        for label, answer in check.expect.items():
            assert label in taxonomy.faults, f"{check.id} expects for unknown {label}"
            assert answer in check.answers, f"{check.id}: {label} -> {answer}"
            assert answer != check.normal, f"{check.id}: {label} expects the normal answer"
        assert check.sources and all(s.strip() for s in check.sources), f"{check.id} cites no source"


def test_every_check_is_used_by_some_fault(taxonomy: Taxonomy) -> None:
    used = {c for f in taxonomy.faults.values() for c in (*f.confirm, *f.rule_out)}
    assert used == set(taxonomy.checks)


def test_expected_answer(taxonomy: Taxonomy) -> None:
    motor = taxonomy.check("motor_test")
    assert motor.expected_answer("thruster_failure") == "one_dead"
    assert motor.expected_answer("tether_snag") == motor.normal


def test_a_check_whose_expectation_is_not_an_answer_is_refused() -> None:
    with pytest.raises(ValueError, match="not among its answers"):
        Check(id="c", title="t", ask="a", answers=("yes", "no"), normal="yes", expect={"x": "maybe"})
    with pytest.raises(msgspec.ValidationError, match="normal answer"):
        msgspec.convert({"id": "c", "title": "t", "ask": "a", "answers": ["yes"], "normal": "no"}, Check)


def test_unknown_labels_and_checks_name_the_known_ones(taxonomy: Taxonomy) -> None:
    with pytest.raises(ValueError, match="thruster_failure"):
        taxonomy.fault("kraken")
    with pytest.raises(ValueError, match="motor_test"):
        taxonomy.check("ask_the_kraken")


def test_an_operator_confirmed_cause_adds_a_label(taxonomy: Taxonomy) -> None:
    grown = taxonomy.with_label("weed_on_shaft", "weed wound on a thruster shaft")
    assert grown.fault("weed_on_shaft").learned
    assert grown.fault("weed_on_shaft").paper_class == "other"
    assert set(grown.labels) == {*taxonomy.labels, "weed_on_shaft"}
    assert "weed_on_shaft" not in taxonomy.faults  # the shipped taxonomy is unchanged
    assert taxonomy.with_label("tether_snag", "again") is taxonomy
    assert load_taxonomy() is load_taxonomy()
