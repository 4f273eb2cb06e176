"""What `aura telemetry` sends to join a link, checked against the simulated ArduSub that answers it."""

from collections import Counter
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from aura.services.telemetry.config import TelemetrySettings
from aura.services.telemetry.joining import NEEDED, SENT_TYPES, heartbeat, stream_requests
from aura.sim.simulation import Simulation
from aura.sim.vehicle_link import VehicleLink

AURA = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)


def over_the_wire(msg: Any) -> Any:
    return mavlink.MAVLink(None).parse_char(msg.pack(AURA))


def rates(link: VehicleLink, seconds: float) -> Counter[str]:
    counts: Counter[str] = Counter()
    for _ in range(round(seconds / link.sim.dt)):
        counts.update(m.get_type() for m in link.step())
    return counts


@pytest.mark.parametrize("how", ["interval", "data_stream"])
def test_requests_bring_every_needed_message_to_the_asked_rate(how: str) -> None:
    link = VehicleLink(Simulation("bluerov2", pilot="hover", seed=1))
    for request in stream_requests(TelemetrySettings(stream_request=how, stream_rate=10.0), 1, 1):
        link.handle(over_the_wire(request))
    counts = rates(link, 5.0)
    for name in NEEDED:
        assert 48 <= counts[name] <= 52, name
    assert counts["PARAM_VALUE"] == 1  # FRAME_CONFIG, asked once


def test_no_request_asks_nothing_but_the_frame() -> None:
    requests = stream_requests(TelemetrySettings(stream_request="none"), 1, 1)
    assert [m.get_type() for m in requests] == ["PARAM_REQUEST_READ"]


def test_nothing_aura_sends_moves_the_vehicle() -> None:
    link = VehicleLink(Simulation("bluerov2", pilot=None, seed=1, armed=False))
    sent = [heartbeat(), *stream_requests(TelemetrySettings(), 1, 1),
            *stream_requests(TelemetrySettings(stream_request="data_stream"), 1, 1)]
    assert {m.get_type() for m in sent} <= SENT_TYPES
    for msg in sent:
        link.handle(over_the_wire(msg))
    rates(link, 4.0)
    assert not link.sim.armed and link.sim.mode == "ALT_HOLD"
    assert link.sim.rc == (1500.0,) * 6
    assert not link.failsafe_gcs  # an onboard computer's heartbeat is not a ground station's
    assert heartbeat().type == mavlink.MAV_TYPE_ONBOARD_CONTROLLER
