"""The twin's settings: the `[twin]` section of AURA's configuration file."""

from typing import Annotated, Literal

import msgspec

# The real channels a re-anchor may adopt.
ANCHOR_CHANNELS = ("roll", "pitch", "yaw", "roll_rate", "pitch_rate", "yaw_rate", "depth", "climb", "vn", "ve", "vd")
# The real channels the twin may follow at every sample.
FOLLOW_CHANNELS = frozenset({"roll", "pitch", "roll_rate", "pitch_rate"})
Positive = Annotated[float, msgspec.Meta(gt=0.0)]
NonNegative = Annotated[float, msgspec.Meta(ge=0.0)]


class TwinSettings(msgspec.Struct, kw_only=True, forbid_unknown_fields=True):
    # A built-in parameter set (bluerov2, heavy_vonbenzon2022, heavy_wu2018) or a TOML file from `aura twin fit`.
    params: str = "bluerov2"
    # The frame the twin expects; None takes the parameter set's. A real sample naming another is refused.
    frame: Literal["vectored", "vectored_6dof"] | None = None
    # pilot: the pilot's six channels and the mode go through the controller (servo outputs predicted);
    # servo: the real SERVO_OUTPUT_RAW drives the thrusters (open loop, servo outputs not predicted).
    input: Literal["pilot", "servo"] = "pilot"
    # Scheduled re-anchor to the real state every this many seconds of vehicle time (0: never).
    reanchor_period: NonNegative = 10.0
    # No two re-anchors closer than this in vehicle time (mode changes and arming re-anchor too).
    reanchor_min_interval: NonNegative = 1.0
    # Adopt the real heading (depth) when the pilot releases the yaw stick (in ALT_HOLD, the throttle): ArduSub
    # captures its heading (depth) target there, and the twin then captures the same one, not its own drift.
    # Off by default: `aura bench detect` showed no gain in detection or false alarms (the shipped models
    # are calibrated without it; a model records it in its re-anchoring policy).
    retarget_on_release: bool = False
    # The real channels the twin adopts when it re-anchors (leave out velocities a vehicle without a DVL
    # only dead-reckons); vd falls back to -climb.
    anchor: list[str] = msgspec.field(default_factory=lambda: list(ANCHOR_CHANNELS))
    # The real channels the twin takes at every sample, not only when it re-anchors (roll, pitch and their
    # rates): on a vehicle not commissioned its attitude dynamics (where the centres of mass and buoyancy sit
    # against the thrusters) are not known, so the twin flies on the vehicle's own attitude instead of its
    # own, and the detector leaves them out (its `leave_out`). Empty: the twin's own attitude.
    follow: list[str] = []
    # A real value older than this (s) is not used to re-anchor.
    max_age: Positive = 1.0
    # Real samples further apart than this (s) are a gap: the twin re-anchors instead of predicting across.
    max_gap: Positive = 2.0
    # Vehicle time going back more than this (s) is a restart of the vehicle's clock; less is out of order.
    restart_after: Positive = 5.0
    # Physics step (s) and physics steps per control period (controller and hydrodynamic wrench).
    physics_dt: Annotated[float, msgspec.Meta(gt=0.0, le=0.004)] = 0.004
    substeps: Annotated[int, msgspec.Meta(ge=1, le=50)] = 5
    # At most one log line per kind of bad input per this many seconds of wall time.
    log_interval: Positive = 30.0

    def __post_init__(self) -> None:
        unknown = set(self.anchor) - set(ANCHOR_CHANNELS)
        if unknown:
            raise ValueError(f"anchor: unknown channels {sorted(unknown)}; valid: {', '.join(ANCHOR_CHANNELS)}")
        if set(self.follow) - FOLLOW_CHANNELS:
            raise ValueError(f"follow: unknown channels {sorted(set(self.follow) - FOLLOW_CHANNELS)}; "
                             f"valid: {', '.join(sorted(FOLLOW_CHANNELS))}")
        if self.max_gap < self.reanchor_min_interval:
            # A gap re-anchors; keeping it above the minimum interval keeps gaps from storming.
            raise ValueError("max_gap must be at least reanchor_min_interval")
        if 0.0 < self.reanchor_period < self.reanchor_min_interval:
            raise ValueError("reanchor_period must be at least reanchor_min_interval")
