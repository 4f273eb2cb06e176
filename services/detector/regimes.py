"""Operating regimes of the pilot's commands, which the normative model is conditioned on.

The residual spread depends strongly on what the pilot is doing: with the sticks at rest the twin
follows the vehicle closely; under a held command the model's hydrodynamic and thrust errors show;
for a couple of seconds after a stick moves the vehicle and the twin accelerate differently. One
pooled covariance would be too wide at rest (blind to small faults) and too narrow after a stick
change (false alarms), so the model holds a mean and covariance per regime:

- `steady`: every stick at neutral and none moved for `transient_s`;
- `manoeuvre`: some stick held off neutral, none moved for `transient_s`;
- `transient`: a stick moved less than `transient_s` ago.

The regime comes from the real sample's pilot channels (MANUAL_CONTROL or RC_CHANNELS), which the
detector sees as they are; when they are missing the pooled statistics are used.

The twin re-anchors to the real state on a fixed schedule, so integrated errors (heading above all:
a twin that turns 2 % slower is degrees off after a long turn) grow from zero after each anchor. The
regime therefore also names the phase since the twin's last re-anchor, one of the bins that start at
`phase_edges` (s): `manoeuvre:2` is a held command late in the re-anchoring period.
"""

import math
from collections.abc import Sequence

from aura.common.channels import PILOT_CHANNELS
from aura.common.schemas import Telemetry

REGIMES: tuple[str, ...] = ("steady", "manoeuvre", "transient")
NEUTRAL_US = 1500.0


def regime_names(phase_edges: Sequence[float]) -> tuple[str, ...]:
    if not phase_edges:
        return REGIMES
    return tuple(f"{r}:{i}" for r in REGIMES for i in range(len(phase_edges)))


class RegimeTracker:
    def __init__(self, *, transient_s: float = 2.0, deadband_us: float = 25.0, max_age_s: float = 1.0,
                 phase_edges: Sequence[float] = ()) -> None:
        self.transient_s = transient_s
        self.deadband_us = deadband_us
        self.max_age_s = max_age_s
        self.phase_edges = tuple(phase_edges)
        self._last: tuple[float, ...] | None = None
        self._changed = -math.inf
        self._anchor = -math.inf
        self._known = False

    @property
    def held_since(self) -> float | None:
        """When the sticks last moved (vehicle time; -inf: not since the start), None when they are not known."""
        return self._changed if self._known else None

    def regime(self, real: Telemetry, twin: Telemetry | None = None) -> str | None:
        """The regime of this sample, or None when the pilot's commands are not known."""
        stick = self._stick(real)
        self._known = stick is not None
        if not self.phase_edges or stick is None:
            return stick
        if twin is not None and twin.reanchored:
            self._anchor = twin.t
        since = real.t - self._anchor
        phase = 0
        for i, edge in enumerate(self.phase_edges):
            if since >= edge:
                phase = i
        return f"{stick}:{phase}"

    def _stick(self, real: Telemetry) -> str | None:
        offsets = []
        values = real.values
        for name in PILOT_CHANNELS:
            reading = values.get(name)
            if reading is None or reading.age > self.max_age_s or not math.isfinite(reading.value):
                return None
            offsets.append(reading.value - NEUTRAL_US)
        # Quantised to twice the deadband: a stick's jitter is not a command change.
        now = tuple(float(round(x / (2.0 * self.deadband_us))) for x in offsets)
        if now != self._last:
            if self._last is not None:
                self._changed = real.t
            self._last = now
        if real.t - self._changed < self.transient_s:
            return "transient"
        return "manoeuvre" if any(abs(x) > self.deadband_us for x in offsets) else "steady"

    def restart(self) -> None:
        self._known = False
        self._last = None
        self._changed = -math.inf
        self._anchor = -math.inf
