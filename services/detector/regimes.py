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
    """The regime of each real sample; also when the pilot's channels came, and whether a stick change came
    so late after the reading before it that the twin, which flies on them, is still catching up."""

    def __init__(self, *, transient_s: float = 2.0, deadband_us: float = 25.0, max_age_s: float = 1.0,
                 phase_edges: Sequence[float] = (), max_stick_gap_s: float = math.inf,
                 unseen_sticks_s: float = 0.0) -> None:
        self.transient_s = transient_s
        self.deadband_us = deadband_us
        self.max_age_s = max_age_s
        self.phase_edges = tuple(phase_edges)
        self.max_stick_gap_s = max_stick_gap_s
        self.unseen_sticks_s = unseen_sticks_s
        self._last: tuple[float, ...] | None = None
        self._changed = -math.inf
        self._anchor = -math.inf
        self._known = False
        self._sent = -math.inf  # when the vehicle sent the pilot's channels last seen
        self._unseen_until = -math.inf

    def sticks_unseen(self, t: float) -> bool:
        """Whether the twin is still catching up with a stick change it learnt of late."""
        return t < self._unseen_until

    def sticks_pending(self, since: float) -> bool:
        """Whether the pilot's channels as of ``since`` are still to come: they are reported, but the last came
        from the vehicle before it (a ground station's log has them at 2 Hz)."""
        return self._known and self._sent < since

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
        sent = real.t - values[PILOT_CHANNELS[0]].age  # the pilot's channels all come in one RC_CHANNELS
        if now != self._last:
            if self._last is not None:
                self._changed = real.t
                if sent - self._sent > self.max_stick_gap_s:
                    self._unseen_until = sent + self.unseen_sticks_s
            self._last = now
        self._sent = sent
        if real.t - self._changed < self.transient_s:
            return "transient"
        return "manoeuvre" if any(abs(x) > self.deadband_us for x in offsets) else "steady"

    def restart(self) -> None:
        self._known = False
        self._last = None
        self._changed = -math.inf
        self._anchor = -math.inf
        self._sent = -math.inf
        self._unseen_until = -math.inf
