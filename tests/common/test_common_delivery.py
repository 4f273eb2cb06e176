"""How events travel (aura.common.delivery): which keys are events, and the wire's compression."""

import zlib

import pytest

from aura.common.delivery import COMPRESS_ABOVE, is_event, wire
from aura.common.keys import Keys
from aura.common.schemas import MAX_INFLATED, Anomaly, PayloadError, decode, encode, schema_of
from aura.lab.fakes.samples import build


def test_the_event_keys_and_only_those() -> None:
    keys = Keys("t/aura")
    for key in (keys.anomaly, keys.characterisation, keys.dialog_agent("s1"), keys.dialog_operator("s1"),
                keys.diagnosis, keys.diagnosis_ack("s1"), keys.detector_control, keys.dialog_all, keys.everything):
        assert is_event(keys, key), key
    for key in (keys.telemetry_real, keys.telemetry_twin, keys.memory_search, keys.dialog_history("s1"),
                keys.health("agent_b"), "other/aura/anomaly", "not a /// key"):
        assert not is_event(keys, key), key


def test_a_large_payload_is_compressed_and_read_back() -> None:
    anomaly = build([("servo3", 1500.0, 1700.0, 1.0)], statustext="x" * (2 * COMPRESS_ABOVE))
    raw = encode(anomaly)
    sent = wire(raw)
    assert len(raw) > COMPRESS_ABOVE and len(sent) < len(raw)
    assert decode(sent, Anomaly) == decode(raw, Anomaly)
    assert schema_of(sent) == "aura.anomaly/1"
    small = encode(build([("servo3", 1500.0, 1700.0, 1.0)]))
    if len(small) <= COMPRESS_ABOVE:
        assert wire(small) == small


def test_compressed_garbage_and_bombs_are_clear_errors() -> None:
    with pytest.raises(PayloadError, match="inflates past"):
        decode(zlib.compress(b"\0" * (MAX_INFLATED + 1)), Anomaly)
    with pytest.raises(PayloadError, match="neither msgpack nor"):
        decode(b"\x78\x9c not zlib at all", Anomaly)
    with pytest.raises(PayloadError, match="not an AURA payload"):
        decode(zlib.compress(b"\x93\x01\x02\x03"), Anomaly)
