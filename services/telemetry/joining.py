"""What AURA sends on the vehicle's link, all of it: it joins as a listening onboard component.

Its own HEARTBEAT (an onboard controller, no autopilot), stream-rate requests for the messages it reads,
and a read of FRAME_CONFIG. Nothing that moves the vehicle: no MANUAL_CONTROL, no RC override, no
arming or mode command, never as the pilot's ground station (system 255, component 190).
"""

from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from aura.services.telemetry.config import TelemetrySettings

# The messages the samples are made of (SCALED_PRESSURE2: the depth sensor, for the operator's checks; RAW_IMU:
# the compass's field, for the compass test).
NEEDED = ("ATTITUDE", "VFR_HUD", "GLOBAL_POSITION_INT", "SERVO_OUTPUT_RAW", "RC_CHANNELS", "SYS_STATUS",
          "SCALED_PRESSURE2", "RAW_IMU")  # fmt: skip
# ArduPilot's stream groups that carry them, for REQUEST_DATA_STREAM.
NEEDED_STREAMS = (
    mavlink.MAV_DATA_STREAM_RAW_SENSORS, mavlink.MAV_DATA_STREAM_EXTENDED_STATUS, mavlink.MAV_DATA_STREAM_RC_CHANNELS,
    mavlink.MAV_DATA_STREAM_POSITION, mavlink.MAV_DATA_STREAM_EXTRA1, mavlink.MAV_DATA_STREAM_EXTRA2,
)  # fmt: skip
SENT_TYPES = frozenset({"HEARTBEAT", "COMMAND_LONG", "REQUEST_DATA_STREAM", "PARAM_REQUEST_READ"})
_IDS = {cls.msgname: msg_id for msg_id, cls in mavlink.mavlink_map.items()}


def heartbeat() -> Any:
    return mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID,
                                             0, 0, mavlink.MAV_STATE_ACTIVE, 3)


def stream_requests(settings: TelemetrySettings, system: int, component: int) -> list[Any]:
    """The requests that bring the needed messages to `stream_rate`, and the frame's parameter."""
    out: list[Any] = []
    if settings.stream_request == "interval":
        interval_us = 1e6 / settings.stream_rate
        for name in NEEDED:
            out.append(mavlink.MAVLink_command_long_message(
                system, component, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, _IDS[name], interval_us, 0, 0, 0, 0, 0))
    elif settings.stream_request == "data_stream":
        rate = max(1, round(settings.stream_rate))
        out.extend(mavlink.MAVLink_request_data_stream_message(system, component, stream, rate, 1)
                   for stream in NEEDED_STREAMS)
    out.append(mavlink.MAVLink_param_request_read_message(system, component, b"FRAME_CONFIG", -1))
    for msg in out:
        assert msg.get_type() in SENT_TYPES
    return out
