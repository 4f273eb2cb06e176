"""The reliability battery's own inputs: malformed payloads no reader accepts, and CRC-valid garbage MAVLink."""

import random

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from aura.common.schemas import PAYLOADS, PayloadError, decode
from aura.lab.bench.reliability import _percentile, _slope, garbage_mavlink, malformed


@pytest.mark.parametrize("payload_type", PAYLOADS, ids=lambda p: p.SCHEMA)
def test_no_malformed_payload_is_accepted(payload_type: type) -> None:
    rng = random.Random(3)
    for data in malformed(rng, payload_type.SCHEMA, 40):
        with pytest.raises(PayloadError):
            decode(data, payload_type)


def test_garbage_mavlink_passes_the_crc() -> None:
    parser = mav.MAVLink(None)
    frames = list(garbage_mavlink(random.Random(1), 40))
    parsed = [m for frame in frames for m in (parser.parse_buffer(frame) or [])]
    assert len(parsed) == 40
    assert {m.get_type() for m in parsed} == {"ATTITUDE", "GLOBAL_POSITION_INT", "HEARTBEAT", "SERVO_OUTPUT_RAW"}
    assert any(m.get_srcSystem() == 42 for m in parsed)  # another system's heartbeat


def test_the_figures_helpers() -> None:
    assert _slope([(0.0, 1.0), (1.0, 3.0), (2.0, 5.0)]) == pytest.approx(2.0)
    assert _percentile([1.0, 2.0, 3.0, 4.0, 10.0], 0.95) == 10.0
    assert _percentile([], 0.5) is None
