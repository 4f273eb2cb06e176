"""The earth frame's north and east turned into the body's surge and sway (FRD) by the heading."""

import math


def to_body(north: float, east: float, yaw: float) -> tuple[float, float]:
    """(surge, sway) of a north/east vector at heading ``yaw`` (rad)."""
    c, s = math.cos(yaw), math.sin(yaw)
    return c * north + s * east, -s * north + c * east
