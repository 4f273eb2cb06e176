"""Synthetic aura.anomaly/1 payloads for memory's tests and bench (``data/synthetic.toml`` says how).

The generator is a stand-in for the detector: it gives each fault class the residual pattern the taxonomy
describes and varies magnitude, side and pilot profile, so that a held-out draw differs from the primed
ones the way the issue asks. It shares no code with the signature it is used to test.
"""

import math
import random
import tomllib
from dataclasses import dataclass
from functools import cache
from importlib.resources import files

import msgspec

from aura.common.channels import CHANNELS, SENSOR_CHANNELS, wrap_angle
from aura.common.schemas import Anomaly, SignatureEntry


class _Fault(msgspec.Struct, frozen=True):
    label: str
    shares: dict[str, float]
    attenuation: float = 0.0


class _Profile(msgspec.Struct, frozen=True):
    gain: dict[str, float]
    moving: dict[str, float]


class _Spec(msgspec.Struct, frozen=True):
    noise: float
    spill: float
    fault: list[_Fault]
    profile: dict[str, _Profile]


@cache
def _spec() -> _Spec:
    text = (files("aura.lab.fakes") / "data" / "synthetic.toml").read_text()
    return msgspec.convert(tomllib.loads(text), _Spec)


def labels() -> list[str]:
    return [f.label for f in _spec().fault]


def profiles() -> list[str]:
    return list(_spec().profile)


@dataclass(frozen=True)
class Draw:
    label: str
    magnitude: float  # how many times past the detection threshold
    side: int  # 0..3: which thruster, which way it lists, which quadrant the pull comes from
    profile: str
    heavy: bool = False  # BlueROV2 Heavy: four vertical thrusters


def _expand(key: str, draw: Draw, rng: random.Random) -> dict[str, float]:
    horizontal = [f"servo{n}" for n in range(1, 5)]
    vertical = [f"servo{n}" for n in (range(5, 9) if draw.heavy else range(5, 7))]
    one_h = horizontal[draw.side % 4]
    one_v = vertical[draw.side % len(vertical)]
    azimuth = math.radians(45.0 + 90.0 * draw.side + rng.uniform(-30, 30))
    table: dict[str, dict[str, float]] = {
        "@one_h": {one_h: 1.0},
        "@rest_h": {c: 1.0 / 3 for c in horizontal if c != one_h},
        "@one_v": {one_v: 1.0},
        "@rest_v": {c: 1.0 / (len(vertical) - 1) for c in vertical if c != one_v},
        "@all_h": {c: rng.uniform(0.6, 1.4) / 4 for c in horizontal},
        "@all_v": {c: rng.uniform(0.7, 1.3) / len(vertical) for c in vertical},
        "@tilt": {("roll" if draw.side % 2 == 0 else "pitch"): 1.0},
        "@tilt_rate": {("roll_rate" if draw.side % 2 == 0 else "pitch_rate"): 1.0},
        "@hvel": {"vn": math.cos(azimuth) ** 2, "ve": math.sin(azimuth) ** 2},
    }
    return table.get(key, {key: 1.0})


def anomaly(draw: Draw, rng: random.Random, *, anomaly_id: str = "a1", t: float = 100.0) -> Anomaly:
    spec = _spec()
    fault = next((f for f in spec.fault if f.label == draw.label), None)
    if fault is None:
        raise ValueError(f"the synthetic generator has no pattern for {draw.label!r}; it knows {', '.join(labels())}")
    profile = spec.profile[draw.profile]
    shares: dict[str, float] = {}
    for key, weight in fault.shares.items():
        for name, part in _expand(key, draw, rng).items():
            gain = profile.gain.get(key, 1.0) * (profile.gain.get(name, 1.0) if name != key else 1.0)
            value = weight * part * gain
            shares[name] = shares.get(name, 0.0) + value * math.exp(rng.gauss(0.0, spec.noise))
    # A larger fault spills into channels it does not drive.
    spill_total = spec.spill * draw.magnitude
    # the barometers carry no share of a residual's MD², so no spill either
    background = rng.sample([c for c in CHANNELS if not c.startswith("pilot_") and c not in SENSOR_CHANNELS], 6)
    for name in background:
        shares[name] = shares.get(name, 0.0) + spill_total / len(background)
    total = sum(shares.values())
    contributions = {name: value / total for name, value in shares.items()}
    threshold = 22.5
    md2 = threshold * draw.magnitude
    entries = []
    sign = 1.0 if draw.side < 2 else -1.0
    for name, share in sorted(contributions.items(), key=lambda kv: -kv[1]):
        ch = CHANNELS[name]
        expected = profile.moving.get(name, 0.0)
        scale = {"rad": 0.05, "rad/s": 0.05, "m/s": 0.1, "m": 0.2, "us": 0.0, "V": 0.2}.get(ch.unit, 0.1)
        if ch.unit == "us":
            expected_mav, deviation_mav = 1500.0, sign * 60.0 * math.sqrt(share * md2 / threshold)
            entries.append(SignatureEntry(
                channel=name, mavlink_msg=ch.mavlink_msg, field=ch.field, unit=ch.mavlink_unit,
                expected=expected_mav, observed=expected_mav + deviation_mav, deviation=deviation_mav))
            continue
        if fault.attenuation and expected:
            observed = expected * (1.0 - fault.attenuation * rng.uniform(0.8, 1.2))
        else:
            observed = expected + sign * scale * math.sqrt(share * md2)
        deviation = wrap_angle(observed - expected) if ch.angle else observed - expected
        entries.append(SignatureEntry(
            channel=name, mavlink_msg=ch.mavlink_msg, field=ch.field, unit=ch.mavlink_unit,
            expected=ch.as_mavlink(expected), observed=ch.as_mavlink(observed), deviation=deviation * ch.to_mavlink))
    return Anomaly(id=anomaly_id, t=t, onset_t=t - 2.0, detected_t=t, md2=md2, threshold=threshold,
                   dof=len(CHANNELS) - len(SENSOR_CHANNELS),
                   p_value=math.exp(-md2 / 2), contributions=contributions, signature=entries,
                   mode="ALT_HOLD" if draw.profile != "turning" else "STABILIZE",
                   frame="vectored_6dof" if draw.heavy else "vectored")


def primed_draw(label: str, rng: random.Random) -> Draw:
    """A case to prime memory with: moderate magnitude, the first side, a hovering or transiting pilot."""
    return Draw(label, rng.uniform(1.2, 2.0), 0, rng.choice(["hover", "transit"]))


def held_out_draw(label: str, rng: random.Random) -> Draw:
    """A query that differs from the primed ones in magnitude, side and pilot profile."""
    magnitude = rng.choice([rng.uniform(1.02, 1.1), rng.uniform(3.0, 8.0)])
    return Draw(label, magnitude, rng.choice([1, 2, 3]), rng.choice(["turning", "survey"]), heavy=rng.random() < 0.3)
