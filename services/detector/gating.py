"""When detection is held off, and why: disarmed, MOTOR_DETECT, settling after arming or a mode change,
at the surface (breaching makes depth and attitude jump), or the link fell silent."""

import math

from aura.common.schemas import Telemetry
from aura.services.detector.config import DetectorSettings


class Gatekeeper:
    def __init__(self, settings: DetectorSettings) -> None:
        self.settling_s = settings.settling_s
        self.surface_depth = settings.surface_depth
        self._last_mode: str | None = None
        self._last_armed: bool | None = None
        self._settle_until = -math.inf

    def reason(self, real: Telemetry) -> str | None:
        """The gate this real sample falls under, or None when detection may run."""
        t = real.t
        if real.mode != self._last_mode or (real.armed is True and self._last_armed is not True):
            if self._last_mode is not None or real.armed is True:
                self._settle_until = t + self.settling_s
            self._last_mode = real.mode
        self._last_armed = real.armed
        if real.link == "silent":
            return "link_silent"
        if real.armed is False:
            return "disarmed"
        if real.mode == "MOTOR_DETECT":
            return "motor_detect"
        depth = real.values.get("depth")
        if depth is not None and depth.value < self.surface_depth:
            return "surface"
        if t < self._settle_until:
            return "settling"
        return None

    def restart(self) -> None:
        self._last_mode = None
        self._last_armed = None
        self._settle_until = -math.inf
