"""Scripted pilots: `profile(name)` is a function of time returning (mode, rc[6]).

RC order is ArduSub's: pitch, roll, throttle, yaw, forward, lateral (µs, 1500 neutral). Every profile
repeats, so a run of any length stays within a few metres of depth of where it started.
"""

from collections.abc import Callable

Rc = tuple[float, float, float, float, float, float]
Pilot = Callable[[float], tuple[str, Rc]]


def _rc(throttle: float = 1500, yaw: float = 1500, forward: float = 1500, lateral: float = 1500) -> Rc:
    return (1500.0, 1500.0, float(throttle), float(yaw), float(forward), float(lateral))


NEUTRAL: Rc = _rc()

# (duration s, mode, rc) segments, played in a loop.
_SCRIPTS: dict[str, tuple[tuple[float, str, Rc], ...]] = {
    "hover": ((60.0, "ALT_HOLD", NEUTRAL),),
    "descend": (
        (10.0, "ALT_HOLD", NEUTRAL),
        (15.0, "ALT_HOLD", _rc(throttle=1350)),
        (10.0, "ALT_HOLD", NEUTRAL),
        (15.0, "ALT_HOLD", _rc(throttle=1650)),
    ),
    "yaw": (
        (10.0, "STABILIZE", NEUTRAL),
        (8.0, "STABILIZE", _rc(yaw=1650)),
        (10.0, "STABILIZE", NEUTRAL),
        (8.0, "STABILIZE", _rc(yaw=1350)),
    ),
    "transit": (
        (5.0, "ALT_HOLD", NEUTRAL),
        (30.0, "ALT_HOLD", _rc(forward=1700)),
        (5.0, "ALT_HOLD", NEUTRAL),
        (6.0, "ALT_HOLD", _rc(yaw=1700)),
    ),
    "mission": (
        (10.0, "ALT_HOLD", NEUTRAL),
        (10.0, "ALT_HOLD", _rc(throttle=1350)),
        (20.0, "ALT_HOLD", _rc(forward=1700)),
        (6.0, "ALT_HOLD", _rc(yaw=1650)),
        (15.0, "STABILIZE", _rc(forward=1650)),
        (10.0, "ALT_HOLD", _rc(lateral=1650)),
        (10.0, "ALT_HOLD", NEUTRAL),
        (6.0, "ALT_HOLD", _rc(yaw=1350)),
        (10.0, "ALT_HOLD", _rc(throttle=1650)),
        (13.0, "ALT_HOLD", _rc(forward=1350)),
    ),
}
PROFILES = tuple(_SCRIPTS)
# Flown only to commission a vehicle: `aura commission` asks for 10 min of strafes, which the profiles above
# barely fly (the mission's 10 s in 110). Not a profile the benches score.
_COMMISSIONING_SCRIPTS = {
    "strafe": (
        (1.0, "ALT_HOLD", NEUTRAL),
        (29.0, "ALT_HOLD", _rc(lateral=1650)),
        (1.0, "ALT_HOLD", NEUTRAL),
        (29.0, "ALT_HOLD", _rc(lateral=1350)),
    ),
}
COMMISSIONING_PROFILES = PROFILES + tuple(_COMMISSIONING_SCRIPTS)


def profile(name: str) -> Pilot:
    try:
        script = _SCRIPTS.get(name) or _COMMISSIONING_SCRIPTS[name]
    except KeyError:
        raise ValueError(f"unknown pilot profile {name!r}; valid: {', '.join(COMMISSIONING_PROFILES)}") from None
    period = sum(seg[0] for seg in script)

    def pilot(t: float) -> tuple[str, Rc]:
        x = t % period
        for duration, mode, rc in script:
            if x < duration:
                return mode, rc
            x -= duration
        return script[-1][1], script[-1][2]

    return pilot
