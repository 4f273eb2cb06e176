"""The deterministic reasoning both agents share: facts from an anomaly, causes ranked, checks chosen.

Named "rules (deterministic)" wherever its output appears. Its only inputs are the ``aura.anomaly/1``
payload, the operator-confirmed cases memory retrieved (their labels, ids and similarity, never their
text), and the operator's answers to catalogue checks. Nothing else, and no free text, moves a score, so
a lesson or a document that tries to give orders changes nothing here.

1. :func:`cues` reads the signature into a few numbers in [0, 1]: how much of MD² sits on the heading,
   whether the heading moved without a yaw rate, whether one thruster output stands out, and so on.
2. Each fault in ``faults.toml`` weighs those cues (its ``cues`` table); the weighted sum is a score and
   ``exp(score)`` a prior. A past case with the same label multiplies it by ``exp(case_weight * r)``, where
   ``r`` rises from 0 to 1 as its similarity crosses ``case_ramp`` (`aura calibrate-cases` measures both);
   and since the operator confirmed that label for an anomaly this alike, the label is credited with the
   best-fitting pattern's score in proportion to how close the case is (and how much closer than any case
   of another cause), so that a learned cause (or one the patterns miss) is not outweighed by the pattern
   the operator already overruled. What memory's cases taught of each cause (its models, see
   :mod:`aura.common.label_models`) adds to the patterns, and a case of a cause the patterns rule out loses its
   weight unless it is a twin of the anomaly.
3. An answer to a catalogue check updates the belief with Bayes' rule, the catalogue's ``expect`` table
   being the likelihood (an operator misses a sign more often than they report one that is not there).
   The next check is the one expected to shrink the belief's entropy the most.
"""

import contextlib
import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import msgspec

from aura.common.channels import CHANNELS, HORIZONTAL_SERVOS, HORIZONTAL_YAW, VERTICAL_LIFT, VERTICAL_SERVOS
from aura.common.schemas import (
    Anomaly,
    CheckAnswer,
    HeldVelocity,
    Hypothesis,
    LabelModel,
    RetrievedCase,
    SearchHit,
    SignatureEntry,
)
from aura.common.taxonomy import UNKNOWN, Check, Taxonomy
from aura.common.thruster import table as t200

# What counts as a deviation worth stating, per MAVLink unit of a signature entry.
FLOORS: dict[str, float] = {"deg": 3.0, "us": 20.0, "mm": 100.0, "cm/s": 10.0, "m/s": 0.1, "rad": 0.05,
                            "rad/s": 0.05, "mV": 300.0, "cA": 30.0}
# A deviation of this size in each unit weighs one when the payload carries no shares of MD².
SCALES: dict[str, float] = {"deg": 10.0, "us": 100.0, "mm": 300.0, "cm/s": 20.0, "m/s": 0.2, "rad": 0.1,
                            "rad/s": 0.1, "mV": 500.0, "cA": 100.0}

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
}
CUES: tuple[str, ...] = tuple(CUE_TEXT)
# Cues read from the telemetry window around onset, which memory does not keep with a stored case.
WINDOW_CUES: frozenset[str] = frozenset({"mag_statustext"})
# Cues that speak of the conditions more than of the fault (a normal draw needs busy thrusters): evidence for
# ranking causes, but no part of how alike two anomalies are.
CONDITION_CUES: frozenset[str] = frozenset({"draw_normal"})
SIMILARITY_CUES: tuple[str, ...] = tuple(k for k in CUES if k not in CONDITION_CUES)


CONFIDENT = 0.9  # the paper's confirmation level: a cause held this sure is one the operator is asked to confirm
VERIFY_GAIN_SHARE = 0.5  # a confident cause's own check is asked if it tells at least this share of the best one's


class Weights(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """How the evidence is weighed; an agent's settings may carry their own."""

    unknown_score: float = 0.6  # the score of a cause nobody catalogued: leads when no pattern fits
    # A past case's log-weight at full similarity, and the similarities at which it starts to rise and is full: on
    # the calibration spread, cases of another cause are often 0.8-0.9 alike (`aura calibrate-cases` suggests these).
    case_weight: float = 5.0
    case_ramp: tuple[float, float] = (0.85, 0.9)
    min_case_score: float = 0.6  # similarity below which a retrieved case is not relevant
    noise: float = 0.1  # an operator's chance of missing what a check shows (see `likelihood`)


DEFAULT_WEIGHTS = Weights()


class Scored(msgspec.Struct, kw_only=True):
    """One cause with its belief, the evidence for it, and what supports it."""

    label: str
    probability: float
    score: float
    evidence: list[str] = []
    sources: list[str] = []  # case ids first, then the taxonomy's sources
    test: str | None = None


# --- facts -------------------------------------------------------------------------------------------


def _si(entry: SignatureEntry) -> float:
    """The entry's deviation in SI units (depth positive down, climb positive up)."""
    ch = CHANNELS.get(entry.channel)
    if ch is None or ch.to_mavlink == 0.0:
        return entry.deviation
    return entry.deviation / ch.to_mavlink


def significant(entry: SignatureEntry, anomaly: Anomaly | None = None, share: float = 0.15) -> bool:
    """Worth stating: above its unit's floor, or carrying a fair share of MD²."""
    if not all(math.isfinite(v) for v in (entry.expected, entry.observed, entry.deviation)):
        return False
    if anomaly is not None and anomaly.contributions.get(entry.channel, 0.0) >= share:
        return True
    return abs(entry.deviation) >= FLOORS.get(entry.unit, 0.0) and entry.deviation != 0.0


_NAMES: dict[str, str] = {"heading": "vehicle heading", "groundspeed": "ground speed", "climb": "climb rate",
                          "depth": "depth", "yaw": "yaw", "roll": "roll", "pitch": "pitch",
                          "yaw_rate": "yaw rate", "roll_rate": "roll rate", "pitch_rate": "pitch rate",
                          "vn": "north velocity", "ve": "east velocity", "vd": "down velocity",
                          "battery_voltage": "battery voltage", "battery_current": "battery current"}


def _quantity(entry: SignatureEntry, value: float) -> str:
    if entry.channel == "depth" and entry.unit == "mm":
        return f"{-value / 1000.0:.2f} m"
    if entry.unit == "rad":
        return f"{math.degrees(value):.0f} degrees"
    if entry.unit == "rad/s":
        return f"{math.degrees(value):.1f} degrees per second"
    if entry.unit == "deg":
        return f"{value:.0f} degrees"
    if entry.unit == "us":
        return f"{value:.0f} µs"
    if entry.unit == "cm/s":
        return f"{value / 100.0:.2f} m/s"
    if entry.unit == "mV":
        return f"{value / 1000.0:.2f} V"
    if entry.unit == "cA":
        return f"{value / 100.0:.2f} A"
    return f"{value:.2f} {entry.unit}"


def fact(entry: SignatureEntry) -> str:
    """One deviation in plain words, e.g. "Observed vehicle heading is 35 degrees, while expected heading
    is 2 degrees." The MAVLink source is named for everything but the paper's heading example."""
    if entry.channel.startswith("servo"):
        name = f"thruster output {entry.mavlink_msg}.{entry.field}"
        short = "output"
    else:
        name = _NAMES.get(entry.channel, entry.channel.replace("_", " "))
        short = name.removeprefix("vehicle ")
        if entry.channel != "heading":
            name = f"{name} ({entry.mavlink_msg}.{entry.field})"
    return (f"Observed {name} is {_quantity(entry, entry.observed)}, "
            f"while expected {short} is {_quantity(entry, entry.expected)}.")


def ordered_signature(anomaly: Anomaly) -> list[SignatureEntry]:
    """The significant entries, the largest share of MD² (then the largest relative deviation) first."""
    entries = [e for e in anomaly.signature if significant(e, anomaly)]

    def weight(e: SignatureEntry) -> tuple[float, float]:
        return (anomaly.contributions.get(e.channel, 0.0), abs(e.deviation) / SCALES.get(e.unit, 1.0))

    return sorted(entries, key=weight, reverse=True)


def held_fact(held: HeldVelocity) -> str:
    """What the hold test saw, in plain words."""
    text = (f"With the sticks unchanged, the vehicle's own speed changed: surge from {held.surge_before:.2f} to "
            f"{held.surge_now:.2f} m/s, sway from {held.sway_before:.2f} to {held.sway_now:.2f} m/s")
    moved = _output_steps(held)
    if moved and _held_outputs(held) > 0.0:
        steps = ", ".join(f"{n} {d:+.0f} µs" for n, d in moved.items())
        return f"{text}; the horizontal thruster outputs moved meanwhile ({steps})."
    return f"{text}, with the horizontal thruster outputs steady." if moved else f"{text}."


def facts(anomaly: Anomaly, limit: int = 6) -> list[str]:
    entries = ordered_signature(anomaly)
    if any(e.channel == "heading" for e in entries):
        entries = [e for e in entries if e.channel != "yaw"]  # the same angle twice says nothing new
    first = [held_fact(anomaly.held)] if anomaly.held is not None else []
    return [*first, *(fact(e) for e in entries)][:limit]


# --- cues --------------------------------------------------------------------------------------------


def shares(anomaly: Anomaly) -> dict[str, float]:
    """Each channel's share of MD²: the payload's own, else the scaled squared deviations."""
    finite = {k: v for k, v in anomaly.contributions.items() if math.isfinite(v) and v > 0.0}
    total = sum(finite.values())
    if total > 0.0:
        return {k: v / total for k, v in finite.items()}
    raw = {e.channel: (e.deviation / SCALES.get(e.unit, 1.0)) ** 2 for e in anomaly.signature
           if math.isfinite(e.deviation) and significant(e) and e.channel != DRAW_CHANNEL}
    total = sum(raw.values())
    return {k: v / total for k, v in raw.items()} if total > 0.0 else {}


def _clamp(x: float) -> float:
    return 0.0 if not math.isfinite(x) else min(1.0, max(0.0, x))


def _ramp(x: float, bounds: tuple[float, float]) -> float:
    """0 up to bounds[0], rising linearly to 1 at bounds[1] (falling, where bounds[1] is the smaller)."""
    return _clamp((x - bounds[0]) / (bounds[1] - bounds[0]))


def cues(anomaly: Anomaly) -> dict[str, float]:
    """The signature read as the cues the taxonomy's patterns speak of, each in [0, 1]."""
    share = shares(anomaly)
    entries = {e.channel: e for e in anomaly.signature if math.isfinite(e.deviation)}

    def s(*names: str) -> float:
        return _clamp(sum(share.get(n, 0.0) for n in names))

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
    deeper = _clamp(_si(depth) / 0.3) if depth is not None and significant(depth) else 0.0
    shallower = _clamp(-_si(depth) / 0.3) if depth is not None and significant(depth) else 0.0
    v_weight = _clamp(s(*VERTICAL_SERVOS) / 0.2)  # how much the vertical outputs matter at all
    top = ranked[0] if ranked else 0.0
    climb = _climb_departure(entries)
    answer = _yaw_answer(entries)
    within = _yaw_within_thrust(entries.get("yaw_rate"), [entries[n] for n in HORIZONTAL_SERVOS if n in entries])
    speedup = _held_speedup(anomaly.held) if anomaly.held is not None else _twin_speedup(entries.get("groundspeed"))
    said = " ".join(st.text.lower() for tm in anomaly.window_real for st in tm.statustext)
    lost, reduced, normal = _draw(entries)
    lift = _lift_departure(entries) * _clamp(v_even) if len(vertical) >= 2 else 0.0
    return {
        "heading": heading,
        "heading_no_rate": _clamp(heading - 2.0 * yaw_rate) if heading > 0.0 else 0.0,
        "yaw_rate": yaw_rate,
        "attitude": s("roll", "pitch", "roll_rate", "pitch_rate"),
        "depth": s("depth"),
        "deeper": deeper,
        "shallower": shallower,
        "vertical_rate": s("climb", "vd"),
        "horizontal_velocity": s("vn", "ve", "groundspeed"),
        "slower": _clamp(-speedup),
        "faster": _clamp(speedup),
        "servo_horizontal": s(*HORIZONTAL_SERVOS),
        "servo_vertical": s(*VERTICAL_SERVOS),
        "servo_single": _clamp(single) if len(ranked) >= 1 and s(*HORIZONTAL_SERVOS, *VERTICAL_SERVOS) > 0.05 else 0.0,
        "servo_large": _clamp((top - 120.0) / 180.0),
        "servo_moderate": _clamp(min((top - 30.0) / 50.0, (220.0 - top) / 60.0)) * _clamp(single),
        "servo_vertical_uneven": _clamp(1.0 - v_even) * v_weight if len(vertical) >= 2 else 0.0,
        "servo_vertical_even": _clamp(v_even) * v_weight if len(vertical) >= 2 else 0.0,
        "lift_up": _ramp(lift, LIFT_US),
        "lift_down": _ramp(-lift, LIFT_US),
        "yaw_within_thrust": within * _clamp(yaw_rate / 0.2),
        "held_outputs": _held_outputs(anomaly.held) if anomaly.held is not None else 0.0,
        "yaw_resisted": _clamp(-answer),
        "yaw_driven": _clamp(answer),
        "moved": _ramp(_velocity_departure(entries), MOVED_MS),
        "sinking": _ramp(-climb, CLIMB_MS),
        "rising": _ramp(climb, CLIMB_MS),
        "mag_statustext": 1.0 if "mag" in said and ("anomaly" in said or "inconsistent" in said) else 0.0,
        "draw_lost": lost,
        "draw_reduced": reduced,
        "draw_normal": normal,
    }


DRAW_CHANNEL = "battery_current"  # the detector's entry: the current since onset against the T200 table's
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
    sure = _ramp(missing / (DRAW_NOISE_A + DRAW_GAIN * total), DRAW_SIGNIFICANT) * _ramp(share, DRAW_BEYOND)
    reduced = _ramp(share, DRAW_REDUCED[0]) * _ramp(share, DRAW_REDUCED[1])
    idlest = min(drawn.get(name, 0.0) for name in HORIZONTAL_SERVOS)
    normal = _ramp(idlest, DRAW_BUSY_A) * _ramp(abs(missing) / max(idlest, 0.05), (0.3, 0.15))
    # ... and only where the outputs that part from the twin's are horizontal ones: a dead vertical
    # thruster idling near neutral leaves the horizontal thrusters drawing as they should.
    apart = {name: abs(e.deviation) for name, e in entries.items() if name in drawn}
    horizontal = sum(apart.get(name, 0.0) for name in HORIZONTAL_SERVOS)
    normal *= _ramp(horizontal / max(sum(apart.values()), 1e-9), (0.5, 0.8))
    return _ramp(share, DRAW_LOST) * sure, reduced * sure, normal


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
    busy = _ramp(output, BUSY_OUTPUT)
    low, high = YAW_KICK_PER_OUTPUT
    per_output = abs(_si(yaw_rate)) / max(output, 1e-3)
    return busy * _ramp(per_output, (high, low))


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
    consistent = _clamp((abs(pattern) - 0.6) / 0.3)
    return math.copysign(1.0, rate.deviation * demand) * consistent * _clamp(abs(demand) / len(moved) / YAW_ANSWER_US)


MOVED_MS = (0.2, 0.5)  # m/s of ground velocity off the twin's at which the `moved` cue starts and saturates


def _velocity_departure(entries: Mapping[str, SignatureEntry]) -> float:
    """How far (m/s) the vehicle's ground velocity is from the twin's: the north/east difference where the
    signature has it, and at least the ground speed's."""
    gs = entries.get("groundspeed")
    speed = abs(_si(gs)) if gs is not None and significant(gs) else 0.0
    vn, ve = entries.get("vn"), entries.get("ve")
    north = _si(vn) if vn is not None else 0.0
    east = _si(ve) if ve is not None else 0.0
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
        return _si(climb)
    vd = entries.get("vd")
    return -_si(vd) if vd is not None else 0.0


# Under held sticks the horizontal outputs of a healthy vehicle wander by a few µs (their 1 s mean by about
# 2 µs); the heading controller answering a new turning moment moves them by tens.
HELD_OUTPUTS_US = (5.0, 10.0)  # RMS change at which the cue starts and saturates


def _output_steps(held: HeldVelocity) -> dict[str, float]:
    """Each horizontal output's change (µs) while the sticks were held, for the outputs reported both times."""
    return {n: held.outputs_now[n] - held.outputs_before[n] for n in held.outputs_now if n in held.outputs_before}


def _held_outputs(held: HeldVelocity) -> float:
    """How much the horizontal outputs changed while the sticks were held (the RMS over the thrusters)."""
    steps = _output_steps(held)
    if not steps:
        return 0.0
    rms = math.sqrt(sum(d * d for d in steps.values()) / len(steps))
    return _ramp(rms, HELD_OUTPUTS_US)


# --- cases -------------------------------------------------------------------------------------------

def _cosine(u: Sequence[float], v: Sequence[float]) -> float:
    nu, nv = math.sqrt(sum(x * x for x in u)), math.sqrt(sum(x * x for x in v))
    return _clamp(sum(x * y for x, y in zip(u, v, strict=True)) / (nu * nv)) if nu > 0.0 and nv > 0.0 else 0.0


def _observed_yaw(anomaly: Anomaly) -> float | None:
    """The vehicle's heading at detection (rad), from the signature's yaw or compass heading."""
    for entry in anomaly.signature:
        if entry.channel in ("yaw", "heading") and math.isfinite(entry.observed):
            return entry.observed if entry.channel == "yaw" else math.radians(entry.observed)
    return None


def body_shares(anomaly: Anomaly) -> dict[str, float]:
    """The shares of MD² with the north and east velocities turned into the vehicle's surge and sway.

    Which way the vehicle happened to point says nothing of the cause: a weak thruster met heading north and
    one met heading east put MD² on different channels of the earth frame, and on the same ones of the body's.
    Without a heading to turn them by, north and east stay as they are.
    """
    out = dict(shares(anomaly))
    earth = out.get("vn", 0.0) + out.get("ve", 0.0)
    if earth <= 0.0:
        return out
    if anomaly.held is not None:
        surge = anomaly.held.surge_now - anomaly.held.surge_before
        sway = anomaly.held.sway_now - anomaly.held.sway_before
    else:
        yaw = _observed_yaw(anomaly)
        if yaw is None:
            return out
        entries = {e.channel: e for e in anomaly.signature if math.isfinite(e.deviation)}
        north, east = (_si(entries[n]) if n in entries else 0.0 for n in ("vn", "ve"))
        c, s = math.cos(yaw), math.sin(yaw)
        surge, sway = c * north + s * east, -s * north + c * east
    size = surge * surge + sway * sway
    if size <= 0.0:
        return out
    out.pop("vn", None)
    out.pop("ve", None)
    out["surge"], out["sway"] = earth * surge * surge / size, earth * sway * sway / size
    return out


def compared_shares(anomaly: Anomaly) -> dict[str, float]:
    """The shares of MD² as two anomalies are compared: velocities in the body's frame (`body_shares`), and each
    layer's thruster outputs by rank, busiest first (`servo_h1`, `servo_v2`...): a weak thruster on the left is
    the same cause as one on the right, and the cues still say whether one output or all of them departed."""
    out = body_shares(anomaly)
    for layer, names in (("h", HORIZONTAL_SERVOS), ("v", VERTICAL_SERVOS)):
        ranked = sorted((out.pop(n, 0.0) for n in names), reverse=True)
        out.update({f"servo_{layer}{i}": v for i, v in enumerate(ranked, start=1) if v > 0.0})
    return out


def similarity(a: Anomaly, b: Anomaly) -> float:
    """How alike two anomalies are, in [0, 1]: where MD² sits, channel by channel (`compared_shares`), and
    which cues show.

    Memory ranks cases by fusing ranks, which says which case is nearest but not how near; this says
    how near, so that a case can be judged relevant or not on the same scale whatever memory does.
    (Half and half: on anomalies from the simulator this told faults apart best of the blends tried.)
    """
    sa, sb = compared_shares(a), compared_shares(b)
    names = sorted(set(sa) | set(sb))
    ca, cb = cues(a), cues(b)
    # a stored case has lost its window: compare only the cues both can show
    keys = SIMILARITY_CUES if a.window_real and b.window_real else tuple(
        k for k in SIMILARITY_CUES if k not in WINDOW_CUES)
    return (0.5 * _cosine([math.sqrt(sa.get(n, 0.0)) for n in names], [math.sqrt(sb.get(n, 0.0)) for n in names])
            + 0.5 * _cosine([ca[k] for k in keys], [cb[k] for k in keys]))


def case_from_hit(hit: SearchHit, anomaly: Anomaly | None = None) -> RetrievedCase | None:
    """A memory hit as a retrieved case, or None when it carries no usable label.

    Memory's hit payload is the stored case: its confirmed label (``label``, or ``root_cause.label``),
    its lesson (``lesson`` or ``corrected_characterisation``) and its anomaly. Given the anomaly at hand
    and a case that carries its own, the score is their :func:`similarity`; otherwise memory's score.
    """
    payload = hit.payload
    label = payload.get("label")
    root = payload.get("root_cause")
    if not isinstance(label, str) and isinstance(root, Mapping):
        label = root.get("label")
    if payload.get("false_alarm") is True and not isinstance(label, str):
        label = "false_alarm"
    lesson = payload.get("lesson", payload.get("corrected_characterisation", ""))
    case_id = payload.get("case_id", hit.id)
    score = float(hit.score)
    stored = payload.get("anomaly")
    if anomaly is not None and isinstance(stored, Mapping):
        with contextlib.suppress(msgspec.ValidationError):  # another shape: memory's own score stands
            score = similarity(anomaly, msgspec.convert(stored, Anomaly))
    led = payload.get("led")
    overturned = led.get("label") if isinstance(led, Mapping) else None
    overturned = overturned if isinstance(overturned, str) and overturned not in (label, UNKNOWN) else None
    try:
        return msgspec.convert({"case_id": str(case_id or hit.id), "label": label, "lesson": str(lesson or ""),
                                "score": score, "overturned": overturned}, RetrievedCase)
    except (msgspec.ValidationError, TypeError, ValueError):
        return None


def relevant(cases: Iterable[RetrievedCase], weights: Weights = DEFAULT_WEIGHTS) -> list[RetrievedCase]:
    return sorted((c for c in cases if math.isfinite(c.score) and c.score >= weights.min_case_score),
                  key=lambda c: -c.score)


# --- belief ------------------------------------------------------------------------------------------


def _softmax(scores: Mapping[str, float]) -> dict[str, float]:
    top = max(scores.values())
    raw = {k: math.exp(v - top) for k, v in scores.items()}
    total = sum(raw.values())
    return {k: v / total for k, v in raw.items()}


def indifferent(label: str, taxonomy: Taxonomy | None) -> bool:
    """A cause the catalogue cannot speak for: ``unknown``, or (given the taxonomy) one it does not describe,
    such as a cause an operator taught, whose answers to the checks nobody catalogued."""
    if label == UNKNOWN:
        return True
    fault = taxonomy.faults.get(label) if taxonomy is not None else None
    return taxonomy is not None and (fault is None or fault.learned)


# An operator overlooks a sign that is there more often than they report one that is not (a snagged tether
# felt slack is likelier than a free one felt caught): a finding that is not there is this share as likely.
FALSE_FINDING_SHARE = 0.2


def likelihood(check: Check, label: str, answer: str, noise: float, taxonomy: Taxonomy | None = None) -> float:
    """P(answer | label is the cause): the catalogue's expected answer, misread.

    ``noise`` is the chance of missing what the check shows under this cause (the normal answer comes
    back); reporting a finding that is not there, ``FALSE_FINDING_SHARE`` of that, is shared among the
    other abnormal answers. A cause the catalogue cannot speak for (see :func:`indifferent`) answers as a
    cause drawn at random from the taxonomy would: mostly the normal answer, and the one a catalogued cause
    predicts about as rarely as that cause is one of many. Without the taxonomy, every answer alike.
    """
    n = len(check.answers)
    if n < 2:
        return 1.0
    if indifferent(label, taxonomy) and label not in check.expect:  # (a taught cause's findings are expected)
        described = [k for k, f in taxonomy.faults.items() if not f.learned] if taxonomy is not None else []
        if not described:
            return 1.0 / n
        return sum(likelihood(check, k, answer, noise) for k in described) / len(described)
    expected = check.expected_answer(label)
    false_finding = FALSE_FINDING_SHARE * noise
    if expected == check.normal:
        return 1.0 - false_finding if answer == expected else false_finding / (n - 1)
    if answer == check.normal:
        return noise
    others = n - 2  # the abnormal answers besides the expected one
    if answer == expected:
        return 1.0 - noise - (false_finding if others else 0.0)
    return false_finding / others


def entropy(belief: Mapping[str, float]) -> float:
    return -sum(p * math.log2(p) for p in belief.values() if p > 0.0)


def information_gain(belief: Mapping[str, float], check: Check, noise: float = 0.1,
                     taxonomy: Taxonomy | None = None) -> float:
    """Expected entropy reduction (bits) of the belief from asking ``check``."""
    after = 0.0
    for answer in check.answers:
        joint = {k: p * likelihood(check, k, answer, noise, taxonomy) for k, p in belief.items()}
        p_answer = sum(joint.values())
        if p_answer > 0.0:
            after += p_answer * entropy({k: v / p_answer for k, v in joint.items()})
    return max(0.0, entropy(belief) - after)


def best_check(belief: Mapping[str, float], taxonomy: Taxonomy, asked: Iterable[str] = (),
               noise: float = 0.1) -> tuple[str | None, float]:
    """The check not asked yet that best separates the causes in ``belief``, and its expected gain; but for a
    cause already held CONFIDENT, the check that would verify it (the operator is asked to confirm it, and
    this is what they would look at), while one of its confirming checks is left that tells anything.

    Ties go to a check that confirms the leading cause, then to the catalogue's order. The gain is
    reckoned first over the causes the catalogue speaks for (see :func:`indifferent`), since any check
    seems to tell something of a cause whose answers are unknown; only when those are settled, over all.
    """
    described = {k: p for k, p in belief.items() if not indifferent(k, taxonomy)}
    total = sum(described.values())
    if 0.0 < total < sum(belief.values()):
        found = _best_check({k: p / total for k, p in described.items()}, taxonomy, asked, noise)
        if found[0] is not None:
            return found
    return _best_check(belief, taxonomy, asked, noise)


def _best_check(belief: Mapping[str, float], taxonomy: Taxonomy, asked: Iterable[str],
                noise: float) -> tuple[str | None, float]:
    done = set(asked)
    leader = max(belief, key=lambda k: belief[k]) if belief else UNKNOWN
    confirming = set(taxonomy.faults[leader].confirm) if leader in taxonomy.faults else set()
    order = {c: i for i, c in enumerate(taxonomy.checks)}
    gains = {c.id: round(information_gain(belief, c, noise, taxonomy), 9)
             for c in taxonomy.checks.values() if c.id not in done}
    best_id = max(gains, key=lambda c: (gains[c], int(c in confirming), -order[c]), default=None)
    if best_id is None or gains[best_id] < 1e-4:
        return None, 0.0
    if belief[leader] >= CONFIDENT:  # a cause the operator is asked to confirm: the check that would verify it,
        # unless it tells much less than another (the belief may be wrong, and then that one finds out sooner)
        verifying = [c for c in confirming if c in gains and taxonomy.checks[c].expected_answer(leader)
                     != taxonomy.checks[c].normal]
        verify = max(verifying, key=lambda c: (gains[c], -order[c]), default=None)
        if verify is not None and gains[verify] >= VERIFY_GAIN_SHARE * gains[best_id]:
            return verify, gains[verify]
    return best_id, gains[best_id]


def confirming_check(label: str, taxonomy: Taxonomy, asked: Iterable[str] = ()) -> str | None:
    """The catalogue check that would confirm ``label``: its first confirming check not asked yet."""
    fault = taxonomy.faults.get(label)
    if fault is None:
        return None
    done = set(asked)
    return next((c for c in (*fault.confirm, *fault.rule_out) if c not in done), None)


def rank(
    anomaly: Anomaly,
    taxonomy: Taxonomy,
    cases: Sequence[RetrievedCase] = (),
    answers: Sequence[CheckAnswer] = (),
    weights: Weights = DEFAULT_WEIGHTS,
    *,
    models: Sequence[LabelModel] = (),
) -> list[Scored]:
    """Every taxonomy label (and ``unknown``, and any label a past case or a learned model taught) ranked, best
    first. ``models``: what memory's confirmed cases taught of each cause (see aura.common.label_models)."""
    from aura.common import label_models

    found = cues(anomaly)
    scores: dict[str, float] = {}
    evidence: dict[str, list[str]] = {}
    for label, fault in taxonomy.faults.items():
        terms = [(w * found.get(cue, 0.0), cue) for cue, w in fault.cues.items()]
        scores[label] = sum(t for t, _ in terms)
        evidence[label] = [f"{CUE_TEXT.get(cue, cue)} ({found.get(cue, 0.0):.2f})"
                           for t, cue in sorted(terms, reverse=True) if t >= 0.1]
    taught = {m.label: m.cases for m in models}
    for label, lift in label_models.lifts(found, models, scores, taxonomy).items():
        scores[label] = scores.get(label, 0.0) + lift
        if abs(lift) >= 0.1 or label not in evidence:
            evidence.setdefault(label, []).append(
                f"what {taught[label]} confirmed case(s) taught of this cause ({lift:+.1f})")
    best_pattern = max(scores.values(), default=0.0)
    scores[UNKNOWN] = weights.unknown_score
    evidence[UNKNOWN] = []
    cited: dict[str, list[str]] = {}
    near = relevant(cases, weights)
    nearest: dict[str, float] = {}
    for case in near:
        nearest.setdefault(case.label, case.score)
    for case in near:
        if case.label == "false_alarm":
            continue
        # a case of a cause the patterns rule out is a look-alike: it loses its weight
        credence = label_models.credence(None if indifferent(case.label, taxonomy) else scores.get(case.label),
                                         best_pattern, case.score)
        scores.setdefault(case.label, 0.0)
        evidence.setdefault(case.label, [])
        # the best case counts fully, further ones with the same label a little less each
        n = len(cited.setdefault(case.label, []))
        if n == 0:  # this signature, as the operator read it: it inherits the pattern that fits it best,
            # fully for a twin of this anomaly, not at all for one just past the relevance floor or no nearer
            # than the nearest case of another cause (the cases cannot tell those two apart: the patterns must)
            floor = max([weights.min_case_score, *(v for k, v in nearest.items() if k != case.label)])
            closeness = _clamp((case.score - floor) / max(1e-9, 1.0 - weights.min_case_score))
            scores[case.label] = max(scores[case.label], credence * closeness * best_pattern)
        scores[case.label] += credence * weights.case_weight * _ramp(case.score, weights.case_ramp) / (1 + n)
        cited[case.label].append(case.case_id)
        evidence[case.label].append(f"operator-confirmed case {case.case_id} (similarity {case.score:.2f})")
    belief = _softmax(scores)
    for answer in answers:
        check = taxonomy.checks.get(answer.check)
        if check is None or answer.value not in check.answers:
            continue  # not a catalogue answer: it says nothing the likelihood model knows
        belief = {k: p * likelihood(check, k, answer.value, weights.noise, taxonomy) for k, p in belief.items()}
        total = sum(belief.values())
        belief = {k: v / total for k, v in belief.items()}
        for label in belief:
            if label != UNKNOWN and check.expected_answer(label) == answer.value and label in taxonomy.faults:
                evidence[label].append(f"{check.title}: {answer.value}")
    asked = [a.check for a in answers]
    out = []
    for label, p in belief.items():
        known = taxonomy.faults.get(label)
        sources = [*cited.get(label, []), *(known.sources if known else ())]
        out.append(Scored(label=label, probability=p, score=scores[label], evidence=evidence[label],
                          sources=sources, test=confirming_check(label, taxonomy, asked)))
    out.sort(key=lambda s: (-s.probability, s.label))
    return out


def belief_of(ranked: Iterable[Scored]) -> dict[str, float]:
    return {s.label: s.probability for s in ranked}


def hypotheses(ranked: Sequence[Scored], limit: int = 5) -> list[Hypothesis]:
    """The ranking as dialog hypotheses (labels that fit the payload's label pattern only)."""
    out = []
    for s in ranked[:limit]:
        try:
            out.append(msgspec.convert({"label": s.label, "probability": _clamp(s.probability),
                                        "evidence": s.evidence[:6], "sources": s.sources[:6], "test": s.test},
                                       Hypothesis))
        except msgspec.ValidationError:
            continue
    return out


# --- calibration -------------------------------------------------------------------------------------


def fit_cue_weights(
    examples: Sequence[tuple[str, Anomaly]],
    taxonomy: Taxonomy,
    *,
    pull: float = 0.003,
    keep: float = 0.3,
) -> dict[str, dict[str, float]]:
    """Cue weights for each taxonomy fault, fitted to labelled anomalies (e.g. the detector's, on the
    simulator with known injected faults), for the ``cues`` tables of faults.toml.

    A multinomial logistic fit of the labels on the cues, pulled toward the taxonomy's present weights
    by ``pull`` (an L2 penalty), so that faults with few or no examples keep their hand-set pattern.
    Weights are rounded to 0.1 and those below ``keep`` in size dropped, so the file stays readable.
    """
    import numpy as np
    from scipy.optimize import minimize

    labels = list(taxonomy.faults)
    rows = [(labels.index(label), cues(anomaly)) for label, anomaly in examples if label in taxonomy.faults]
    if not rows:
        raise ValueError("no example carries a taxonomy label")
    x = np.array([[found[c] for c in CUES] for _, found in rows])
    y = np.array([i for i, _ in rows])
    w0 = np.array([[taxonomy.faults[label].cues.get(c, 0.0) for c in CUES] for label in labels])

    def loss(flat: Any) -> tuple[float, Any]:
        w = flat.reshape(w0.shape)
        s = x @ w.T
        s = s - s.max(axis=1, keepdims=True)
        p = np.exp(s)
        p /= p.sum(axis=1, keepdims=True)
        onehot = np.zeros_like(p)
        onehot[np.arange(len(y)), y] = 1.0
        nll = -float(np.log(p[np.arange(len(y)), y]).mean())
        grad = (p - onehot).T @ x / len(y) + 2.0 * pull * (w - w0)
        return nll + pull * float(((w - w0) ** 2).sum()), grad.ravel()

    fitted = minimize(loss, w0.ravel(), jac=True, method="L-BFGS-B").x.reshape(w0.shape)
    return {label: {c: round(float(fitted[i, j]), 1) for j, c in enumerate(CUES) if abs(fitted[i, j]) >= keep}
            for i, label in enumerate(labels)}
