"""Whether the vehicle's departure from the twin is the push of one horizontal thruster giving other thrust than
its output asks (less, none, or more and the wrong way, as a miscalibrated ESC gives): a force and a moment along
that thruster's line, which the mixer's factors give, and not those of a pull where the tether leaves the hull.

A single force F at a point p of the hull turns it by p_x F_y - p_y F_x. A thruster's line is fixed, so its push
moves the vehicle in surge, sway and yaw with the signs of its (forward, lateral, yaw) mixing factors, one way or
the other. A tether leaves the hull at the rear: pulled to one side, the nose turns to the other. So a departure
whose sideways part and yaw go the same way (the nose turns toward where it is pushed) is a push at the front
half of the hull, which is where two of the four horizontal thrusters sit and no tether does; one whose sideways
part and yaw go opposite ways fits a rear thruster and a tether alike, and the cue stays silent there.
"""

import math
from collections.abc import Sequence

from aura.common.channels import HORIZONTAL_SERVOS
from aura.common.schemas import Anomaly, Telemetry
from aura.common.vehicle.frames import to_body
from aura.common.vehicle.mixer import FRAMES, PWM_NEUTRAL, PWM_RANGE
from aura.reasoning.signature import BEFORE_ONSET_GAP_S, ramp

# (forward, lateral, yaw) factors of the horizontal thrusters, the same in both frames AURA models.
HORIZONTAL_AXES: tuple[tuple[float, float, float], ...] = tuple((f[4], f[5], f[2]) for f in FRAMES["vectored"][:4])
# The departure in each axis at which it starts to count and counts fully: m/s of surge and sway, rad/s of yaw (from
# the signature's floor for a rate, and half its floor for a velocity, to three times those).
TRANSLATION_MS = (0.05, 0.15)
YAW_RAD_S = (0.05, 0.15)
# An output this close to neutral asks for no push (inside the T200's deadband): a push along its line is its own.
AT_REST_OUTPUT = 0.05


def _body(tm: Telemetry) -> tuple[float, float, float] | None:
    """(surge, sway, yaw rate) of one sample: the north/east velocity turned into the body frame by its own yaw."""
    vn, ve, yaw, rate = (tm.get(k) for k in ("vn", "ve", "yaw", "yaw_rate"))
    if vn is None or ve is None or yaw is None or rate is None or not all(map(math.isfinite, (vn, ve, yaw, rate))):
        return None
    return (*to_body(vn, ve, yaw), rate)


def departure(anomaly: Anomaly) -> tuple[float, float, float] | None:
    """How much the vehicle's surge, sway (m/s) and yaw rate (rad/s) parted from the twin's since before onset, each
    in its own body frame (the reference as far before onset as the outputs' level before onset is read); None when
    the windows do not hold them."""
    twin = {tm.t: tm for tm in anomaly.window_twin}

    def apart(real: Telemetry) -> tuple[float, float, float] | None:
        other = twin.get(real.t)
        a, b = _body(real), _body(other) if other is not None else None
        return None if a is None or b is None else (a[0] - b[0], a[1] - b[1], a[2] - b[2])

    # Only two samples matter, so they are sought from the end (the cues are read many times over).
    samples = anomaly.window_real
    last = next(((i, d) for i in range(len(samples) - 1, -1, -1) if (d := apart(samples[i])) is not None), None)
    if last is None:
        return None
    end_at, end = last
    cut = anomaly.onset_t - BEFORE_ONSET_GAP_S
    ref = next((d for i in range(end_at - 1, -1, -1) if samples[i].t < cut and (d := apart(samples[i])) is not None),
               None)
    if ref is None:  # nothing that early: the window's first sample
        ref = next((d for i in range(end_at) if (d := apart(samples[i])) is not None), None)
    if ref is None:
        return None
    return end[0] - ref[0], end[1] - ref[1], end[2] - ref[2]


def along_thruster(d: Sequence[float]) -> int | None:
    """The horizontal thruster (0-3) along whose line a departure (surge, sway, yaw) lies, one way or the other."""
    signs = [math.copysign(1.0, x) for x in d]
    for i, axis in enumerate(HORIZONTAL_AXES):
        products = {s * a for s, a in zip(signs, axis, strict=True)}
        if len(products) == 1:
            return i
    return None


def thrust_line(anomaly: Anomaly) -> tuple[float, float]:
    """(line, beyond). Line: 1 where surge, sway and yaw all departed from the twin's as one horizontal thruster's
    push would move them, with the nose turning toward the side the vehicle is pushed to (no pull at the rear does
    that); 0 otherwise. Beyond: the same, where the push goes the way that thruster's output asks or the output is
    at rest, so the thruster gives more than asked or pushes of itself, which no dead or weakened one does."""
    d = departure(anomaly)
    if d is None:
        return 0.0, 0.0
    du, dv, dr = d
    size = min(ramp(abs(du), TRANSLATION_MS), ramp(abs(dv), TRANSLATION_MS), ramp(abs(dr), YAW_RAD_S))
    thruster = along_thruster(d)
    if size <= 0.0 or thruster is None or dv * dr <= 0.0:
        return 0.0, 0.0
    pwm = anomaly.window_real[-1].get(HORIZONTAL_SERVOS[thruster]) if anomaly.window_real else None
    if pwm is None or not math.isfinite(pwm):
        return size, 0.0
    output = (pwm - PWM_NEUTRAL) / PWM_RANGE
    sense = math.copysign(1.0, du) * HORIZONTAL_AXES[thruster][0]  # +1: the push is the thruster's positive one
    beyond = 1.0 if abs(output) < AT_REST_OUTPUT or sense * output > 0.0 else 0.0
    return size, size * beyond
