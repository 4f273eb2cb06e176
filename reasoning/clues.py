"""The cues: the signature read as the numbers in [0, 1] that the taxonomy's patterns weigh (each fault's
``cues`` table in ``faults.toml``), with the physics that makes each tell causes apart."""

import math
from collections.abc import Mapping, Sequence

from aura.common.channels import HORIZONTAL_SERVOS, HORIZONTAL_YAW, VERTICAL_LIFT, VERTICAL_SERVOS
from aura.common.schemas import Anomaly, HeldVelocity, SignatureEntry
from aura.common.thruster import table as t200
from aura.reasoning.climb_step import climb_step
from aura.reasoning.depths import depths_apart
from aura.reasoning.field import field_stepped
from aura.reasoning.gyro import heading_off_gyro
from aura.reasoning.lost_thrust import draw_deficit, moment_fit
from aura.reasoning.pull import pull
from aura.reasoning.signature import (
    DRAW_CHANNEL,
    FLOORS,
    clamp,
    held_outputs,
    ramp,
    shares,
    si,
    significant,
)
from aura.reasoning.thrust import thrust_line
from aura.reasoning.thrust_share import thrust_reversed
from aura.reasoning.vertical import lift_against

CUE_TEXT: dict[str, str] = {
    "heading": "the heading deviates from the twin's",
    "heading_no_rate": "the heading moved with no matching yaw rate",
    "yaw_rate": "the yaw rate deviates from the twin's",
    "attitude": "roll or pitch deviates from the twin's",
    "depth": "the depth deviates from the twin's",
    "deeper": "the vehicle is deeper than the twin",
    "shallower": "the reported depth is shallower than the twin's",
    "vertical_rate": "the vertical speed deviates from the twin's",
    "horizontal_velocity": "the horizontal velocity deviates from the twin's",
    "slower": "the vehicle is slower for the same outputs (than the twin, or than it was under the same sticks)",
    "faster": "the vehicle is faster for the same outputs (than the twin, or than it was under the same sticks)",
    "servo_horizontal": "the horizontal thruster outputs part from the twin's",
    "servo_vertical": "the vertical thruster outputs part from the twin's",
    "servo_single": "one thruster output stands out from the others",
    "servo_large": "a thruster output is far from the twin's (a dead thruster's size)",
    "servo_moderate": "a thruster output is moderately off the twin's (a weak thruster's size)",
    "servo_vertical_uneven": "the vertical outputs are uneven, one side against the other",
    "servo_vertical_even": "the vertical outputs are all pushed the same way",
    "lift_up": "the vertical outputs push up harder than the twin's (the vehicle is heavier than trimmed)",
    "lift_down": "the vertical outputs push down harder than the twin's (the vehicle is lighter than trimmed)",
    "yaw_within_thrust": "the yaw kick is no more than losing one of the hard-working thrusters would give",
    "moved": "the vehicle's ground velocity parts from the twin's by a fair fraction of a metre per second",
    "sinking": "the vehicle sinks against the twin (climb below the twin's)",
    "rising": "the vehicle rises against the twin (climb above the twin's)",
    "yaw_resisted": "the heading controller pushes against the yaw (a turning moment from outside or a lost thrust)",
    "yaw_driven": "the heading controller drives the yaw itself (it chases a heading it reads wrong)",
    "held_outputs": "under unchanged sticks the horizontal outputs changed (holding against a turning moment)",
    "mag_statustext": "the autopilot reported a compass (mag) anomaly",
    "draw_lost": "the battery current lacks about one busy thruster's draw (it gives no thrust and draws nothing)",
    "draw_reduced": "the battery current lacks part of one busy thruster's draw (a weak or fouled thruster)",
    "draw_normal": "every horizontal thruster is busy and draws what its output asks (the cause is outside them)",
    "thrust_line": "surge, sway and yaw parted from the twin's as one front thruster's push would move them",
    "thrust_beyond": "... and that thruster pushes the way its output asks, harder than asked (or of itself, at rest)",
    "heading_off_gyro": "the reported heading did not turn as the gyro's yaw rate says the vehicle turned",
    "depths_apart": "the vehicle's two water-pressure sensors parted, which no motion of the vehicle does",
    "field_stepped": "the strength of the magnetic field the compass reads stepped, which no turn of the vehicle does",
    "lift_against": "the vehicle sank or rose against its vertical outputs' push (a weight they hold it against)",
    "lift_unopposed": "the vertical outputs pushed and the vehicle did not move against them (they follow a reading)",
    "climb_stepped": "the reported climb rate stepped at once, as a reading does and no weight moves the vehicle",
    "climb_built": "the reported climb rate built up over several samples, as the vehicle's own speed does",
    "way_slowed": "the vehicle lost part of its own way and nothing else, as line on the frame slows it",
    "way_pushed": "the vehicle was pushed as no drag does: across its way, ahead, or from rest (a current or a pull)",

    "draw_all": "since onset the battery lacks about all the draw of the busiest thruster's output (it gives nothing)",
    "draw_part": "since onset the battery lacks part of the draw of the busiest thruster's output (it gives part)",
    "moment_within_lift": "roll or pitch stepped by no more than losing a vertical thruster's thrust could give",
    "moment_beyond_lift": "roll or pitch stepped by more than losing any vertical thruster's thrust could give",
    "thrust_reversed": "a thruster pushes against its output: a roll or pitch building against the stabiliser, or a "
                       "yaw kick beyond losing a thruster with its draw kept",
}
CUES: tuple[str, ...] = tuple(CUE_TEXT)
# Cues read from the telemetry window around onset: memory keeps no window, so a stored case keeps these apart
# (its `window_cues`, aura.reasoning.stored_cues).
WINDOW_CUES: frozenset[str] = frozenset({"mag_statustext", "thrust_line", "thrust_beyond", "heading_off_gyro",
                                         "lift_against", "lift_unopposed", "climb_stepped",
                                         "climb_built", "way_slowed", "way_pushed", "draw_all", "draw_part",
                                         "moment_within_lift", "moment_beyond_lift", "thrust_reversed"})
# Cues that speak of the conditions more than of the fault (a normal draw needs busy thrusters): evidence for
# ranking causes, but no part of how alike two anomalies are.
CONDITION_CUES: frozenset[str] = frozenset({"draw_normal"})
SIMILARITY_CUES: tuple[str, ...] = tuple(k for k in CUES if k not in CONDITION_CUES)


def cues(anomaly: Anomaly) -> dict[str, float]:
    """The signature read as the cues the taxonomy's patterns speak of, each in [0, 1]."""
    share = shares(anomaly)
    entries = {e.channel: e for e in anomaly.signature if math.isfinite(e.deviation)}

    def s(*names: str) -> float:
        return clamp(sum(share.get(n, 0.0) for n in names))

    heading = max(s("heading"), s("yaw"))
    yaw_rate = s("yaw_rate")
    servo_dev = {n: abs(entries[n].deviation) for n in (*HORIZONTAL_SERVOS, *VERTICAL_SERVOS)
                 if n in entries and abs(entries[n].deviation) >= FLOORS["us"]}
    ranked = sorted(servo_dev.values(), reverse=True)
    single = (ranked[0] - (ranked[1] if len(ranked) > 1 else 0.0)) / sum(ranked) if ranked else 0.0
    vertical = [entries[n].deviation for n in VERTICAL_SERVOS if n in servo_dev]
    v_abs = sum(abs(d) for d in vertical)
    v_even = abs(sum(vertical)) / v_abs if v_abs > 0.0 else 0.0
    depth = entries.get("depth")
    deeper = clamp(si(depth) / 0.3) if depth is not None and significant(depth) else 0.0
    shallower = clamp(-si(depth) / 0.3) if depth is not None and significant(depth) else 0.0
    v_weight = clamp(s(*VERTICAL_SERVOS) / 0.2)  # how much the vertical outputs matter at all
    top = ranked[0] if ranked else 0.0
    climb = _climb_departure(entries)
    answer = _yaw_answer(entries)
    within = _yaw_within_thrust(entries.get("yaw_rate"), [entries[n] for n in HORIZONTAL_SERVOS if n in entries])
    speedup = _held_speedup(anomaly.held) if anomaly.held is not None else _twin_speedup(entries.get("groundspeed"))
    said = " ".join(st.text.lower() for tm in anomaly.window_real for st in tm.statustext)
    lost, reduced, normal = _draw(entries)
    lift = _lift_departure(entries) * clamp(v_even) if len(vertical) >= 2 else 0.0
    line, beyond = thrust_line(anomaly)
    stepped, built = climb_step(anomaly)
    slowed, pushed = pull(anomaly)
    whole, part = draw_deficit(anomaly)
    within_lift, beyond_lift = moment_fit(anomaly)
    against, unopposed = lift_against(anomaly, lift, max(ramp(lift, LIFT_US), ramp(-lift, LIFT_US)), stepped)
    return {
        "heading": heading,
        "heading_no_rate": clamp(heading - 2.0 * yaw_rate) if heading > 0.0 else 0.0,
        "yaw_rate": yaw_rate,
        "attitude": s("roll", "pitch", "roll_rate", "pitch_rate"),
        "depth": s("depth"),
        "deeper": deeper,
        "shallower": shallower,
        "vertical_rate": s("climb", "vd"),
        "horizontal_velocity": s("vn", "ve", "groundspeed"),
        "slower": clamp(-speedup),
        "faster": clamp(speedup),
        "servo_horizontal": s(*HORIZONTAL_SERVOS),
        "servo_vertical": s(*VERTICAL_SERVOS),
        "servo_single": clamp(single) if len(ranked) >= 1 and s(*HORIZONTAL_SERVOS, *VERTICAL_SERVOS) > 0.05 else 0.0,
        "servo_large": clamp((top - 120.0) / 180.0),
        "servo_moderate": clamp(min((top - 30.0) / 50.0, (220.0 - top) / 60.0)) * clamp(single),
        "servo_vertical_uneven": clamp(1.0 - v_even) * v_weight if len(vertical) >= 2 else 0.0,
        "servo_vertical_even": clamp(v_even) * v_weight if len(vertical) >= 2 else 0.0,
        "lift_up": ramp(lift, LIFT_US),
        "lift_down": ramp(-lift, LIFT_US),
        "yaw_within_thrust": within * clamp(yaw_rate / 0.2),
        "held_outputs": held_outputs(anomaly.held) if anomaly.held is not None else 0.0,
        "yaw_resisted": clamp(-answer),
        "yaw_driven": clamp(answer),
        "moved": ramp(_velocity_departure(entries), MOVED_MS),
        "sinking": ramp(-climb, CLIMB_MS),
        "rising": ramp(climb, CLIMB_MS),
        "mag_statustext": 1.0 if "mag" in said and ("anomaly" in said or "inconsistent" in said) else 0.0,
        "draw_lost": lost,
        "draw_reduced": reduced,
        "draw_normal": normal,
        "thrust_line": line,
        "thrust_beyond": beyond,
        "heading_off_gyro": heading_off_gyro(anomaly),
        "depths_apart": depths_apart(anomaly),
        "field_stepped": field_stepped(anomaly),
        "lift_against": against,
        "lift_unopposed": unopposed,
        "climb_stepped": stepped,
        "climb_built": built,
        "way_slowed": slowed,
        "way_pushed": pushed,
        "draw_all": whole,
        "draw_part": part,
        "moment_within_lift": within_lift,
        "moment_beyond_lift": beyond_lift,
        "thrust_reversed": thrust_reversed(anomaly),
    }


# The missing current as a share of the busiest thruster's draw: about all of it is a dead thruster (or a
# less busy one), about half a weak one; more than all of it is no single thruster.
DRAW_LOST = (0.45, 0.7)
DRAW_REDUCED = ((0.15, 0.3), (0.7, 0.5))
DRAW_BEYOND = (1.6, 1.25)
# The missing current's spread: the sensor's noise and readings taken out of step with the outputs (A), and a
# share of the draw for the table against each unit (the entry already leaves out the sensor's gain error).
DRAW_NOISE_A = 0.1
DRAW_GAIN = 0.02
DRAW_SIGNIFICANT = (2.0, 4.0)  # spreads of missing current at which a deficit starts to count and counts fully
DRAW_BUSY_A = (0.5, 1.2)  # the least busy horizontal thruster's draw at which a normal draw starts to clear them all


def _draw(entries: Mapping[str, SignatureEntry]) -> tuple[float, float, float]:
    """(lost, reduced, normal): what the battery current says of the thrusters, each in [0, 1].

    Normal speaks only for the horizontal thrusters, and only when each of them works: an idle thruster
    draws nothing dead or alive.
    """
    entry = entries.get(DRAW_CHANNEL)
    drawn = {e.channel: t200().current(e.observed) for e in entries.values() if e.channel.startswith("servo")}
    if entry is None or not drawn:
        return 0.0, 0.0, 0.0
    busiest, total = max(drawn.values()), sum(drawn.values())
    missing = (entry.expected - entry.observed) / 100.0
    share = missing / max(busiest, 0.05)
    sure = ramp(missing / (DRAW_NOISE_A + DRAW_GAIN * total), DRAW_SIGNIFICANT) * ramp(share, DRAW_BEYOND)
    reduced = ramp(share, DRAW_REDUCED[0]) * ramp(share, DRAW_REDUCED[1])
    idlest = min(drawn.get(name, 0.0) for name in HORIZONTAL_SERVOS)
    normal = ramp(idlest, DRAW_BUSY_A) * ramp(abs(missing) / max(idlest, 0.05), (0.3, 0.15))
    # ... and only where the outputs that part from the twin's are horizontal ones: a dead vertical
    # thruster idling near neutral leaves the horizontal thrusters drawing as they should.
    apart = {name: abs(e.deviation) for name, e in entries.items() if name in drawn}
    horizontal = sum(apart.get(name, 0.0) for name in HORIZONTAL_SERVOS)
    normal *= ramp(horizontal / max(sum(apart.values()), 1e-9), (0.5, 0.8))
    return ramp(share, DRAW_LOST) * sure, reduced * sure, normal


# A dead horizontal thruster takes away at most its own share of the yaw authority: on the simulated
# BlueROV2 its loss shows, when the detector raises the anomaly, as a yaw-rate kick of up to about 0.6 rad/s
# per unit of the thruster's commanded output (measured over the pilot profiles); a pull from outside
# (a tether) has no such bound.
YAW_KICK_PER_OUTPUT = (0.6, 1.0)  # rad/s per unit output: within below the first, beyond above the second
BUSY_OUTPUT = (0.15, 0.3)  # commanded output below which a thruster's loss is too small to see


def _yaw_within_thrust(yaw_rate: SignatureEntry | None, horizontal: Sequence[SignatureEntry]) -> float:
    """How well the yaw kick fits the loss of one thruster at its commanded output (1: within reach, 0: beyond
    it, or no thruster worked hard enough for its loss to show)."""
    if yaw_rate is None or not horizontal or not significant(yaw_rate):
        return 0.0
    output = max(abs(e.expected - 1500.0) / 400.0 for e in horizontal)
    busy = ramp(output, BUSY_OUTPUT)
    low, high = YAW_KICK_PER_OUTPUT
    per_output = abs(si(yaw_rate)) / max(output, 1e-3)
    return busy * ramp(per_output, (high, low))


def _twin_speedup(gs: SignatureEntry | None) -> float:
    """The vehicle's ground speed against the twin's, as a share of the twin's (negative: slower)."""
    if gs is None or gs.expected <= 0.1 or not significant(gs):
        return 0.0
    return (gs.observed - gs.expected) / gs.expected


def _held_speedup(held: HeldVelocity) -> float:
    """How much of a held-stick change lies along the way the vehicle was going: -1 all of it a slowdown, as drag
    or lost thrust gives; 1 all of it a speed-up, which only a push from behind (a current, a tether) gives."""
    before = math.hypot(held.surge_before, held.sway_before)
    du, dv = held.surge_now - held.surge_before, held.sway_now - held.sway_before
    change = math.hypot(du, dv)
    if before <= 0.1 or change <= 0.0:
        return 0.0
    return (du * held.surge_before + dv * held.sway_before) / (before * change)


YAW_ANSWER_US = 30.0  # the controller's yaw demand off the twin's, per thruster, at which the answer counts fully


def _yaw_answer(entries: Mapping[str, SignatureEntry]) -> float:
    """Whether the heading controller's answer goes with the yaw (+1: it drives it, as when it chases a heading the
    compass reads wrong) or against it (-1: it resists a moment from outside, or a thruster's lost thrust); 0 when
    the horizontal outputs do not form the frame's yaw pattern (as with motors set to reverse) or barely moved."""
    rate = entries.get("yaw_rate")
    if rate is None or not significant(rate) or rate.deviation == 0.0:
        return 0.0
    moved = [entries[n].deviation if n in entries else 0.0 for n in HORIZONTAL_SERVOS]
    total = sum(abs(d) for d in moved)
    if total <= 0.0:
        return 0.0
    demand = sum(y * d for y, d in zip(HORIZONTAL_YAW, moved, strict=True))
    pattern = demand / total  # +-1 when every output moved as a pure yaw demand
    consistent = clamp((abs(pattern) - 0.6) / 0.3)
    return math.copysign(1.0, rate.deviation * demand) * consistent * clamp(abs(demand) / len(moved) / YAW_ANSWER_US)


MOVED_MS = (0.2, 0.5)  # m/s of ground velocity off the twin's at which the `moved` cue starts and saturates


def _velocity_departure(entries: Mapping[str, SignatureEntry]) -> float:
    """How far (m/s) the vehicle's ground velocity is from the twin's: the north/east difference where the
    signature has it, and at least the ground speed's."""
    gs = entries.get("groundspeed")
    speed = abs(si(gs)) if gs is not None and significant(gs) else 0.0
    vn, ve = entries.get("vn"), entries.get("ve")
    north = si(vn) if vn is not None else 0.0
    east = si(ve) if ve is not None else 0.0
    return max(speed, math.hypot(north, east))


CLIMB_MS = (0.02, 0.08)  # m/s of climb off the twin's at which `sinking` and `rising` start and saturate


# The vertical outputs' mean lift off the twin's at which a weight change starts to count and counts fully (µs): a
# vehicle 0.3 kg lighter than trimmed holds its depth 25 µs off the twin's, one 0.3 kg heavier 80 µs (its outputs
# cross the T200's deadband).
LIFT_US = (10.0, 30.0)


def _lift_departure(entries: Mapping[str, SignatureEntry]) -> float:
    """How much harder than the twin's the vertical outputs push the vehicle up (µs; negative: down)."""
    moved = [entries[n].deviation for n in VERTICAL_SERVOS if n in entries]
    return VERTICAL_LIFT * sum(moved) / len(moved) if moved else 0.0


def _climb_departure(entries: Mapping[str, SignatureEntry]) -> float:
    """The vehicle's climb rate less the twin's (m/s, up positive): VFR_HUD's, else GLOBAL_POSITION_INT's."""
    climb = entries.get("climb")
    if climb is not None:
        return si(climb)
    vd = entries.get("vd")
    return -si(vd) if vd is not None else 0.0
