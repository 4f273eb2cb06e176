"""What a pilot reads: the channels and the share of MD² in words, one unit per quantity.

The demo's console, the operator client and the ground-station bridge all say these things; this is where they
are phrased, once. The detector's payloads keep their SI names and values.
"""

import math
from collections.abc import Mapping
from typing import TYPE_CHECKING

from aura.common.channels import PILOT_AXES, SERVO_CHANNELS

if TYPE_CHECKING:
    from aura.common.schemas import Diagnosis
    from aura.common.taxonomy import Taxonomy

_WORDS: dict[str, str] = {
    "roll": "roll", "pitch": "pitch", "yaw": "yaw", "heading": "heading",
    "roll_rate": "roll rate", "pitch_rate": "pitch rate", "yaw_rate": "turn rate",
    "groundspeed": "ground speed", "climb": "climb rate", "depth": "depth",
    "vn": "north speed", "ve": "east speed", "vd": "down speed",
    "battery_voltage": "battery voltage", "battery_current": "battery current",
    **{name: f"thruster {n} output" for n, name in enumerate(SERVO_CHANNELS, start=1)},
    **{f"pilot_{axis}": f"pilot's {axis} stick" for axis in PILOT_AXES},
}  # fmt: skip


def channel_words(name: str) -> str:
    """``vn`` → ``north speed``; a channel without words keeps its name."""
    return _WORDS.get(name, name)


def shares(contributions: Mapping[str, float], top: int = 3, floor: float = 0.05) -> str:
    """Where the vehicle departs from its twin, in words: ``north speed 92%, east speed 8%``.

    Each share is the channel's part of MD², the squared distance between vehicle and twin that raised the
    anomaly; shares below ``floor`` are left out (the first one never is).
    """
    ranked = sorted(((v, k) for k, v in contributions.items() if math.isfinite(v)), reverse=True)
    kept = [(k, v) for i, (v, k) in enumerate(ranked[:top]) if i == 0 or v >= floor]
    return ", ".join(f"{channel_words(k)} {v:.0%}" for k, v in kept)


def shares_sentence(contributions: Mapping[str, float], top: int = 3) -> str:
    """The shares as a sentence a pilot can read without knowing what MD² is."""
    said = shares(contributions, top)
    if not said:
        return "The vehicle departs from its twin."
    return f"Of how far the vehicle departs from its twin: {said}."


# The unit each SI quantity is said in, whatever MAVLink unit the signature carries it in.
_SAY: dict[str, tuple[str, float, str]] = {
    # signature unit: (said unit, factor from that unit, format)
    "cm/s": ("m/s", 0.01, ".2f"), "m/s": ("m/s", 1.0, ".2f"),
    "mm": ("m", 0.001, ".2f"), "m": ("m", 1.0, ".2f"),
    "rad": ("deg", 180.0 / math.pi, ".0f"), "deg": ("deg", 1.0, ".0f"),
    "rad/s": ("deg/s", 180.0 / math.pi, ".1f"), "mV": ("V", 0.001, ".2f"), "V": ("V", 1.0, ".2f"),
    "cA": ("A", 0.01, ".2f"), "A": ("A", 1.0, ".2f"), "us": ("µs", 1.0, ".0f"),
}  # fmt: skip


def quantity(value: float, unit: str, *, depth: bool = False) -> str:
    """A signature value in the unit a pilot reads it in: ``-23.0 cm/s`` → ``-0.23 m/s``.

    ``depth``: GLOBAL_POSITION_INT.relative_alt is an altitude in mm; the pilot reads a depth in m, positive down.
    """
    said, factor, fmt = _SAY.get(unit, (unit, 1.0, ".2f"))
    v = value * factor * (-1.0 if depth else 1.0)
    return f"{v:{fmt}} {said}".rstrip()


def turn_label(who: str, turn: int, kind: str) -> str:
    """A dialog turn numbered as a summary counts the pilot's replies: the agent's question 1 (turn 0), the pilot's
    reply 1 (turn 1), question 2 (turn 2)... The payload's ``turn`` counts both sides."""
    if who == "agent":
        return "conclusion" if kind == "conclusion" else f"question {turn // 2 + 1}"
    return f"reply {(turn + 1) // 2}: {kind.replace('_', ' ')}"


def replies(n: int) -> str:
    return f"{n} {'reply' if n == 1 else 'replies'} from the pilot"


def lesson(diagnosis: "Diagnosis", taxonomy: "Taxonomy | None" = None) -> str:
    """What to look for next time, in a line: where the vehicle departed from its twin, the cause it was, and
    the check that settled it. (Memory keeps the whole corrected characterisation.)"""
    if diagnosis.false_alarm or diagnosis.root_cause is None:
        return "a false alarm: nothing to look for"
    anomaly = diagnosis.anomaly
    where = shares(anomaly.contributions, top=2) or "its channels"
    mode = f" in {anomaly.mode}" if anomaly.mode else ""
    said = f"when the vehicle departs from its twin in {where}{mode}, think of {diagnosis.root_cause.label}"
    answers = [t.answer for t in diagnosis.transcript if t.who == "operator" and t.answer is not None]
    if answers:
        last = answers[-1]
        title = taxonomy.check(last.check).title if taxonomy and last.check in taxonomy.checks else last.check
        said += f"; look first at {title.lower()} ({last.check}): it was {last.value.replace('_', ' ')}"
    return said
