"""The signature in plain words: the facts an agent states."""

import math

from aura.common.schemas import Anomaly, HeldVelocity, SignatureEntry
from aura.reasoning.depths import depths_apart, depths_fact
from aura.reasoning.field import field_fact, field_stepped
from aura.reasoning.signature import held_outputs, ordered_signature, output_steps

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



def held_fact(held: HeldVelocity, test: str = "hold") -> str:
    """What the hold test saw, in plain words; under an outputs event (`test` "outputs"), what it saw as the outputs
    stepped, the speed not (yet) changed."""
    said = "the vehicle's own speed changed" if test == "hold" else "the thruster outputs stepped; the vehicle's speed"
    text = (f"With the sticks unchanged, {said}: surge from {held.surge_before:.2f} to "
            f"{held.surge_now:.2f} m/s, sway from {held.sway_before:.2f} to {held.sway_now:.2f} m/s")
    moved = output_steps(held)
    if moved and held_outputs(held) > 0.0:
        steps = ", ".join(f"{n} {d:+.0f} µs" for n, d in moved.items())
        return f"{text}; the horizontal thruster outputs moved meanwhile ({steps})."
    return f"{text}, with the horizontal thruster outputs steady." if moved else f"{text}."


def facts(anomaly: Anomaly, limit: int = 6) -> list[str]:
    entries = ordered_signature(anomaly)
    if any(e.channel == "heading" for e in entries):
        entries = [e for e in entries if e.channel != "yaw"]  # the same angle twice says nothing new
    first = [held_fact(anomaly.held, anomaly.test)] if anomaly.held is not None else []
    if anomaly.depths is not None and depths_apart(anomaly) > 0.0:
        first.append(depths_fact(anomaly.depths))
    if anomaly.field is not None and field_stepped(anomaly) > 0.0:
        first.append(field_fact(anomaly.field))
    return [*first, *(fact(e) for e in entries)][:limit]
