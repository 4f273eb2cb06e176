"""`[gcs_bridge]` settings: where the pilot's ground station listens, who AURA is on that link, how fast it speaks."""

from typing import Annotated

import msgspec

Positive = Annotated[float, msgspec.Meta(gt=0.0)]
Id = Annotated[int, msgspec.Meta(ge=1, le=255)]


class GcsBridgeSettings(msgspec.Struct, kw_only=True, forbid_unknown_fields=True):
    # pymavlink connection strings on the pilot's MAVLink network: QGroundControl and Cockpit listen on UDP 14550;
    # on BlueOS, an endpoint of its MAVLink router. udpin: waits for the ground station's first packet.
    mavlink: list[str] = msgspec.field(default_factory=lambda: ["udpout:127.0.0.1:14550"])
    # The vehicle's system (a ground station shows a component's STATUSTEXT under the vehicle of its system) and a
    # component of AURA's own: MAV_COMP_ID_ONBOARD_COMPUTER2, the telemetry service being ONBOARD_COMPUTER (191).
    system_id: Id = 1
    component_id: Id = 192
    heartbeat_hz: Positive = 1.0
    # STATUSTEXT messages (chunks) per second, and how many may go at once after a quiet spell: ArduSub itself sends
    # a few a second at most; an anomaly with its characterisation and diagnosis is about six.
    rate: Positive = 10.0
    burst: Annotated[int, msgspec.Meta(ge=1)] = 10
    # Chunks held back by the rate; past this the oldest go, and the log says how many.
    backlog: Annotated[int, msgspec.Meta(ge=1)] = 200
    prefix: str = "AURA"  # every text starts with it, so the pilot knows who speaks
