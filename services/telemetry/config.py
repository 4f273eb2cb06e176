"""`[telemetry]` settings: the MAVLink link, how AURA joins it, and how samples are assembled."""

from typing import Annotated, Literal

import msgspec

Positive = Annotated[float, msgspec.Meta(gt=0.0)]
Id = Annotated[int, msgspec.Meta(ge=1, le=255)]


class TelemetrySettings(msgspec.Struct, kw_only=True, forbid_unknown_fields=True):
    # Any pymavlink connection string: udpin:, udpout:, tcp:, a serial device, or a .tlog to replay.
    mavlink: str = "udpin:0.0.0.0:14550"
    replay_speed: str = "1"  # a .tlog replayed N times real time, or "max"
    baud: int = 115200  # serial links only
    rate: Positive = 10.0  # Hz: samples on <root>/telemetry/real, on vehicle time
    # Streams asked of the autopilot: per message (SET_MESSAGE_INTERVAL), per group
    # (REQUEST_DATA_STREAM, which also changes what the pilot's ground station gets) or not at all.
    stream_request: Literal["interval", "data_stream", "none"] = "interval"
    stream_rate: Positive = 10.0  # Hz asked for each message AURA reads
    # AURA joins as an onboard-computer component of the vehicle's system, never as the pilot (255/190).
    system_id: Id = 1
    component_id: Id = 191  # MAV_COMP_ID_ONBOARD_COMPUTER
    vehicle_system: Id | None = None  # the vehicle to follow; None: the first submarine heard
    gcs_system_id: Id = 255  # the pilot's ground station, whose MANUAL_CONTROL ArduSub obeys
    silent_after: Positive = 2.0  # s of wall time without the vehicle before saying it fell silent
    max_age: Positive = 10.0  # s: an older value is left out of a sample (absent, not stale)
    manual_control_timeout: Positive = 1.0  # s: after this, pilot commands come from RC_CHANNELS
    pilot_gain: Positive = 0.5  # JS_GAIN until the vehicle reports its PilotGain
    statustext_window: Positive = 30.0  # s of STATUSTEXTs carried in each sample
    statustext_max: Annotated[int, msgspec.Meta(ge=0)] = 10


def parse_replay_speed(text: str) -> float | None:
    """`--replay-speed N|max` → N, or None for as fast as the log can be read."""
    if text.strip().lower() == "max":
        return None
    try:
        speed = float(text)
    except ValueError:
        raise ValueError(f"replay speed must be a positive number or 'max', not {text!r}") from None
    if not 0.0 < speed < float("inf"):
        raise ValueError(f"replay speed must be a positive number or 'max', not {text!r}")
    return speed


def is_log(connection: str) -> bool:
    """A recorded telemetry log to replay, rather than a live link."""
    return connection.lower().endswith((".tlog", ".mavlink", ".raw"))
