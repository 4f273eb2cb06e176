"""`[sim]` settings: the simulated vehicle, its pilot, its faults and its MAVLink endpoint."""

from typing import Annotated, Literal

import msgspec

Id = Annotated[int, msgspec.Meta(ge=1, le=255)]

# The parameter set each frame flies when --params is not given.
DEFAULT_PARAMS = {"vectored": "bluerov2", "vectored_6dof": "heavy_vonbenzon2022"}


class SimSettings(msgspec.Struct, kw_only=True, forbid_unknown_fields=True):
    mavlink: str = "udpout:127.0.0.1:14550"  # any pymavlink connection string
    frame: Literal["vectored", "vectored_6dof"] | None = None  # None: the parameter set's (else vectored)
    params: str | None = None  # a built-in parameter set or a .toml file; None: the frame's default
    profile: str = "mission"  # hover, descend, yaw, transit, mission; "none": a ground station flies
    faults: list[str] = []  # NAME[:key=value,...], from the taxonomy
    fault_at: Annotated[float, msgspec.Meta(ge=0.0)] = 60.0  # s of vehicle time
    seed: int | None = None  # None: a fresh seed, logged so that the run can be repeated
    duration: Annotated[float, msgspec.Meta(gt=0.0)] | None = None  # s of vehicle time; None: until stopped
    speed: str = "1"  # N times real time, or "max"
    nominal_vehicle: bool = False  # fly the parameter set as it is, not a randomised real vehicle
    initial_depth: float = 5.0
    system_id: Id = 1
    component_id: Id = 1
    status_every: Annotated[float, msgspec.Meta(gt=0.0)] = 30.0  # s of vehicle time between status lines
    tlog: str | None = None  # also record the link as a ground station's .tlog (stamped on vehicle time)


def parse_speed(text: str) -> float | None:
    """`--speed N|max` → N, or None for as fast as possible."""
    if text.strip().lower() == "max":
        return None
    try:
        speed = float(text)
    except ValueError:
        raise ValueError(f"speed must be a positive number or 'max', not {text!r}") from None
    if not speed > 0.0 or speed == float("inf"):
        raise ValueError(f"speed must be a positive number or 'max', not {text!r}")
    return speed
