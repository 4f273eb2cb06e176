"""aura.common.keys: every key expression of DESIGN.md, under a configurable root."""

import pytest
import zenoh

from aura.common.keys import SERVICES, Keys

ROOTS = ["aura", "fleet/rov2"]


@pytest.mark.parametrize("root", ROOTS)
def test_every_key_of_the_design(root: str) -> None:
    k = Keys(root)
    assert k.telemetry_real == f"{root}/telemetry/real"
    assert k.telemetry_twin == f"{root}/telemetry/twin"
    assert k.anomaly == f"{root}/anomaly"
    assert k.characterisation == f"{root}/characterisation"
    assert k.dialog_agent("s-1") == f"{root}/dialog/s-1/agent"
    assert k.dialog_operator("s-1") == f"{root}/dialog/s-1/operator"
    assert k.dialog_all == f"{root}/dialog/**"
    assert k.dialog_operator_all == f"{root}/dialog/*/operator"
    assert k.dialog_history("s-1") == f"{root}/dialog/s-1/history"
    assert k.dialog_history_all == f"{root}/dialog/*/history"
    assert k.diagnosis == f"{root}/diagnosis"
    assert k.diagnosis_ack("s-1") == f"{root}/diagnosis/ack/s-1"
    assert k.diagnosis_ack_all == f"{root}/diagnosis/ack/*"
    assert k.detector_control == f"{root}/detector/control"
    assert k.memory_search == f"{root}/memory/search"
    assert k.knowledge_search == f"{root}/knowledge/search"
    assert k.health_all == f"{root}/health/*"
    assert k.everything == f"{root}/**"
    for service in SERVICES:
        assert k.health(service) == f"{root}/health/{service}"


def test_default_root_is_aura() -> None:
    assert Keys().anomaly == "aura/anomaly"


def test_health_services_are_the_folder_names() -> None:
    assert set(SERVICES) >= {"telemetry", "twin", "detector", "agent_a", "agent_b", "memory"}
    with pytest.raises(ValueError, match="agent-a"):
        Keys().health("agent-a")


def concrete(k: Keys) -> list[str]:
    return [
        k.telemetry_real, k.telemetry_twin, k.anomaly, k.characterisation, k.dialog_agent("s1"),
        k.dialog_operator("s1"), k.dialog_history("s1"), k.diagnosis, k.diagnosis_ack("s1"), k.detector_control,
        k.memory_search,
        k.knowledge_search, *(k.health(s) for s in SERVICES),
    ]


@pytest.mark.parametrize("root", ROOTS)
def test_keys_are_valid_zenoh_key_expressions(root: str) -> None:
    k = Keys(root)
    for key in [*concrete(k), k.dialog_all, k.dialog_operator_all, k.dialog_history_all, k.diagnosis_ack_all,
                k.health_all, k.everything]:
        assert str(zenoh.KeyExpr(key)) == key


def matches(pattern: str, key: str) -> bool:
    return bool(zenoh.KeyExpr(pattern).intersects(zenoh.KeyExpr(key)))


@pytest.mark.parametrize("root", ROOTS)
def test_wildcards_match_what_they_should(root: str) -> None:
    k = Keys(root)
    keys = concrete(k)
    expected = {
        k.dialog_all: {k.dialog_agent("s1"), k.dialog_operator("s1"), k.dialog_history("s1")},
        k.dialog_operator_all: {k.dialog_operator("s1")},
        k.dialog_history_all: {k.dialog_history("s1")},
        k.diagnosis_ack_all: {k.diagnosis_ack("s1")},
        k.health_all: {k.health(s) for s in SERVICES},
        k.everything: set(keys),
    }
    for pattern, wanted in expected.items():
        assert {key for key in keys if matches(pattern, key)} == wanted, pattern
    assert matches(k.dialog_all, k.dialog_agent("another-session"))
    assert matches(k.dialog_operator_all, k.dialog_operator("another-session"))


def test_roots_keep_vehicles_apart() -> None:
    one, two = Keys("fleet/rov1"), Keys("fleet/rov2")
    for key in concrete(two):
        assert not matches(one.everything, key)
    assert not matches(one.dialog_all, two.dialog_agent("s1"))


@pytest.mark.parametrize("root", ROOTS)
def test_session_of(root: str) -> None:
    k = Keys(root)
    assert k.session_of(k.dialog_agent("s-42")) == "s-42"
    assert k.session_of(k.dialog_operator("s-42")) == "s-42"
    assert k.session_of(k.dialog_history("s-42")) == "s-42"
    assert k.session_of(k.diagnosis_ack("s-42")) == "s-42"
    for key in (k.anomaly, k.diagnosis, k.health("agent_b"), k.telemetry_real, f"{root}/dialog/s-42",
                f"{root}/dialog/s-42/agent/extra", f"{root}/diagnosis/ack"):
        assert k.session_of(key) is None, key


def test_session_of_ignores_another_root() -> None:
    mine, theirs = Keys("fleet/rov1"), Keys("fleet/rov2")
    assert mine.session_of(theirs.dialog_agent("s1")) is None
    assert Keys("aura").session_of("other/dialog/s1/agent") is None
    assert Keys("aura").session_of("auranot/dialog/s1/agent") is None
