"""How much thrust went missing, and whether it is a thruster's to lose: a dead thruster, a weak one and a shifted
payload told apart by the size of what changed, from the vehicle's own telemetry around onset.

The deficit's size. A thruster draws its current only while it turns: a dead one draws nothing of what its output
asks, a weak one (the simulated and the fouled alike give part of their thrust for part of their draw) part of it.
The battery current's change since before onset, against the change the outputs' own T200 draws predict, is the
draw that went missing; as a share of the busiest thruster's draw now it is about 1 for a dead thruster and 1 - e
for one at efficiency e. This is read on the vehicle's own samples (before onset and after), not against the twin's
current, whose model differs from the vehicle by a few tenths of an ampere at rest: that offset cancels.

The moment's size. A vertical thruster turns the vehicle in roll (and, on a frame whose vertical thrusters sit fore
and aft, in pitch) only by the thrust it gave: losing it takes away at most its own thrust's moment, which is
small at idle (a hover's vertical outputs sit at the T200's deadband edge, a fraction of a newton) and grows with
the vertical thrust demanded (a descent, a climb), read on the vertical outputs' mean over the window. A shifted
payload puts the weight's moment on the hull whatever the thrusters do: at the taxonomy's smallest shift (10
degrees) about 0.26 N m on the BlueROV2, the moment of a vertical thruster giving 2.4 N. So a roll or pitch rate
that steps away from the twin's by more than losing the most thrusting vertical thruster could give is no
thruster's; one within it may be.
"""

import math
import statistics

from aura.common.channels import SERVO_CHANNELS, VERTICAL_SERVOS
from aura.common.schemas import Anomaly, Telemetry
from aura.common.thruster import table as t200
from aura.common.vehicle.mixer import FRAMES
from aura.reasoning.signature import median_reading, ramp

# Seconds before onset over which the level before the change is read (the fault starts up to 0.3 s before the
# detector's onset), and after onset from which a sample counts as after it.
BEFORE_S = (1.5, 0.4)
AFTER_S = 0.05
# The current sensor's noise per sample (A), and the share of the draw by which the T200 table and a unit differ.
DRAW_NOISE_A = 0.1
DRAW_GAIN = 0.03
# The busiest thruster's draw, in spreads of the missing current, at which the share starts to count and counts fully.
DRAW_SURE = (3.0, 6.0)
# The missing share of the busiest thruster's draw: all of it (a dead thruster) and part of it (a weak one). Measured
# on development runs (EVALUATION.md, helper `vdead`): dead 0.89-1.02, efficiency 0.2 0.8-0.85, 0.5 0.3-0.43.
ALL_SHARE = ((0.82, 0.9), (1.3, 1.15))
PART_SHARE = ((0.2, 0.3), (0.86, 0.78))
# The roll or pitch rate's step away from the twin's (rad/s) at which it counts at all, and fully: a healthy vehicle's
# rates part from the twin's by about 0.01 rad/s a sample.
RATE_STEP = (0.03, 0.06)
# The largest rate step losing a vertical thruster gives per newton it thrust before onset (rad/s per N), and the step
# any vehicle may show of itself: on the simulated BlueROV2 0.09-0.15 per N when the detector raises it.
STEP_PER_N = 0.2
STEP_FLOOR = 0.05
# The rate step as a multiple of that bound at which it is within it (1 down to WITHIN) or beyond it.
WITHIN = (1.0, 0.7)
BEYOND = (1.3, 2.0)


def _before_after(anomaly: Anomaly) -> tuple[list[Telemetry], list[Telemetry]]:
    real = anomaly.window_real
    before = [tm for tm in real if anomaly.onset_t - BEFORE_S[0] <= tm.t < anomaly.onset_t - BEFORE_S[1]]
    return before, [tm for tm in real if tm.t >= anomaly.onset_t + AFTER_S]


def _servos(tm: Telemetry) -> dict[str, float]:
    return {n: v for n in SERVO_CHANNELS if (v := tm.get(n)) is not None and math.isfinite(v)}


def missing_draw(anomaly: Anomaly) -> tuple[float, float, float] | None:
    """(missing, busiest, spread), A: the current the outputs ask for since before onset and the battery did not
    draw (the mean over the samples after onset), the busiest thruster's draw after onset, and the missing current's
    spread; None without the current and the outputs both before and after onset."""
    before, after = _before_after(anomaly)
    current = median_reading(before, "battery_current")
    levels = {n: v for n in SERVO_CHANNELS if (v := median_reading(before, n)) is not None}
    if current is None or not levels:
        return None
    table = t200()
    asked_before = sum(table.current(v) for v in levels.values())
    missing: list[float] = []
    busiest: list[float] = []
    for tm in after:
        now, outputs = tm.get("battery_current"), _servos(tm)
        if now is None or not math.isfinite(now) or set(outputs) != set(levels):
            continue
        draws = [table.current(v) for v in outputs.values()]
        missing.append((sum(draws) - asked_before) - (now - current))
        busiest.append(max(draws))
    if not missing:
        return None
    spread = DRAW_NOISE_A * math.sqrt(1.0 + 1.0 / len(missing)) + DRAW_GAIN * (asked_before + statistics.fmean(busiest))
    return statistics.fmean(missing), statistics.fmean(busiest), spread


def draw_deficit(anomaly: Anomaly) -> tuple[float, float]:
    """(all, part): the battery lacks about all (all) or a part (part) of the busiest thruster's draw since onset,
    each scaled by how surely that draw stands above the current's noise; 0, 0 without the samples."""
    found = missing_draw(anomaly)
    if found is None:
        return 0.0, 0.0
    missing, busiest, spread = found
    sure = ramp(busiest / spread, DRAW_SURE)
    share = missing / max(busiest, 1e-3)
    whole = ramp(share, ALL_SHARE[0]) * ramp(share, ALL_SHARE[1])
    part = ramp(share, PART_SHARE[0]) * ramp(share, PART_SHARE[1])
    return sure * whole, sure * part


def rate_step(anomaly: Anomaly, names: tuple[str, ...] = ("roll_rate", "pitch_rate")) -> float | None:
    """The largest step (rad/s) of the roll or pitch rate's departure from the twin's after onset, from its level
    before; None without the rates of both. Departure and level are read within one anchoring of the twin: one it
    re-anchored in between (set to the vehicle's state, and then off its own balance) steps of itself, so there the
    vehicle's own rate's step is read instead."""
    twin = {tm.t: tm for tm in anomaly.window_twin}
    anchoring = 0
    rates: dict[str, list[tuple[float, int, float, float]]] = {name: [] for name in names}
    for tm in anomaly.window_real:
        other = twin.get(tm.t)
        if other is None:
            continue
        anchoring += other.reanchored
        for name in names:
            a, b = tm.get(name), other.get(name)
            if a is not None and b is not None and math.isfinite(a) and math.isfinite(b):
                rates[name].append((tm.t, anchoring, a, a - b))  # the vehicle's, its departure from the twin's
    start, end = anomaly.onset_t - BEFORE_S[0], anomaly.onset_t - BEFORE_S[1]
    step: float | None = None
    for series in rates.values():
        since = next((k for t, k, _, _ in series if t >= anomaly.onset_t - AFTER_S), None)
        level = [(k, a, d) for t, k, a, d in series if start <= t < end]
        if since is None or not level:
            continue
        after = [(a, d) for t, k, a, d in series if t >= anomaly.onset_t - AFTER_S and k == since]
        apart = [d for k, _, d in level if k == since]
        found = (max(abs(d - statistics.median(apart)) for _, d in after) if apart else
                 max(abs(a - statistics.median(a for _, a, _ in level)) for a, _ in after))
        step = found if step is None else max(step, found)
    return step


def vertical_thrust(anomaly: Anomaly) -> float | None:
    """The most a vertical thruster was asked to push over the window (N, either way): by the T200 table at the
    vertical outputs' mean, the lift the pilot and the depth hold demand. Not at each output: the controller's answer
    to a roll parts them whatever rolled the vehicle. A thruster idle when the fault struck shows its loss only once
    it is asked to push, so the whole window counts, not only before onset."""
    table = t200()
    thrust: float | None = None
    for tm in anomaly.window_real:
        if tm.t < anomaly.onset_t - BEFORE_S[0]:
            continue
        outputs = [v for n in VERTICAL_SERVOS if (v := tm.get(n)) is not None and math.isfinite(v)]
        if outputs:
            asked = abs(table.at(statistics.fmean(outputs))[0])
            thrust = asked if thrust is None else max(thrust, asked)
    return thrust


def pitches(frame: str | None) -> bool:
    """Whether the frame's vertical thrusters pitch the vehicle (an unknown frame: as if they did)."""
    factors = FRAMES.get(frame or "")
    return factors is None or any(f[1] != 0.0 for f in factors if f[3] != 0.0)


def moment_fit(anomaly: Anomaly) -> tuple[float, float]:
    """(within, beyond): the roll or pitch rate stepped away from the twin's by no more than (within) or by well
    more than (beyond) the loss of the most thrusting vertical thruster could give; 0, 0 where the rates barely
    stepped or the window lacks them."""
    thrust = vertical_thrust(anomaly)
    roll, pitch = rate_step(anomaly, ("roll_rate",)), rate_step(anomaly, ("pitch_rate",))
    if thrust is None or (roll is None and pitch is None):
        return 0.0, 0.0
    bound = STEP_FLOOR + STEP_PER_N * thrust
    # On a frame whose vertical thrusters sit abeam (the BlueROV2's), losing one pitches the vehicle not at all.
    axes = [(s, b) for s, b in ((roll, bound), (pitch, bound if pitches(anomaly.frame) else STEP_FLOOR))
            if s is not None]
    # Each axis by its own step's size: a rate that barely moved says nothing either way.
    beyond = max(ramp(s, RATE_STEP) * ramp(s / b, BEYOND) for s, b in axes)
    within = max(ramp(s, RATE_STEP) * ramp(s / b, WITHIN) for s, b in axes)
    return within * (1.0 - beyond), beyond
