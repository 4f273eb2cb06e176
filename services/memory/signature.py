"""The numeric signature of an anomaly, and its words: built from the aura.anomaly/1 payload alone.

The vector pools the anomaly's share of MD² into channel groups (``data/signature.toml``) so that the
same fault lands near itself whatever its magnitude and side: shares sum to one, the vector has unit
length, mirrored channels (thrusters of one layer, roll and pitch, north and east) are pooled and signs
are folded.
"""

import math
from dataclasses import dataclass
from functools import cache
from importlib.resources import files

import msgspec

from aura.common.channels import CHANNELS
from aura.common.schemas import Anomaly
from aura.common.tomlfile import parse_toml


class _Group(msgspec.Struct, frozen=True):
    name: str
    channels: list[str]
    words: str
    single: str = ""
    spread: str = ""
    common: str = ""
    differential: str = ""


class _Attenuation(msgspec.Struct, frozen=True):
    channels: list[str]
    words: str


class SignatureSpec(msgspec.Struct, frozen=True):
    version: int
    text_share: float
    group: list[_Group]
    attenuation: _Attenuation
    scale: dict[str, float]

    @property
    def dimension(self) -> int:
        return len(self.group) + 2 * sum(1 for g in self.group if g.single) + 1


@cache
def load_spec() -> SignatureSpec:
    text = (files("aura.services.memory") / "data" / "signature.toml").read_text()
    return parse_toml(text, SignatureSpec, "data file signature.toml")


@cache
def _channel_names() -> dict[str, str]:
    """AURA's channel name for each way a payload may name it: ``servo3`` or ``SERVO_OUTPUT_RAW.servo3_raw``."""
    names: dict[str, str] = {}
    for ch in CHANNELS.values():
        names[ch.name] = ch.name
        names[f"{ch.mavlink_msg}.{ch.field}"] = ch.name
    return names


def channel_of(name: str, mavlink_msg: str = "", field: str = "") -> str:
    names = _channel_names()
    found = names.get(name) or names.get(f"{mavlink_msg}.{field}")
    return found or name


@dataclass(frozen=True)
class Signature:
    vector: list[float] | None  # None: the anomaly says nothing usable about its channels
    shares: dict[str, float]  # group name -> share of MD²
    text: str  # the signature's words, for lexical and dense matching
    skipped: int  # entries that were not finite and were left out


def _finite(x: float) -> bool:
    return math.isfinite(x)


def channel_shares(anomaly: Anomaly) -> tuple[dict[str, float], int]:
    """Each channel's share of MD²: the contributions, or squared scaled deviations when there are none."""
    spec = load_spec()
    raw: dict[str, float] = {}
    skipped = 0
    for key, share in anomaly.contributions.items():
        if not _finite(share) or share < 0:
            skipped += 1
            continue
        name = channel_of(key)
        raw[name] = raw.get(name, 0.0) + share
    if not raw:
        for entry in anomaly.signature:
            scale = spec.scale.get(entry.unit, 1.0)
            if not _finite(entry.deviation):
                skipped += 1
                continue
            name = channel_of(entry.channel, entry.mavlink_msg, entry.field)
            raw[name] = raw.get(name, 0.0) + (entry.deviation / scale) ** 2
    total = sum(raw.values())
    if total <= 0:
        return {}, skipped
    return {name: value / total for name, value in raw.items()}, skipped


def _attenuation(anomaly: Anomaly, shares: dict[str, float]) -> float:
    """How much smaller than the twin's the vehicle's answer was (1: no answer, <0: more than expected)."""
    spec = load_spec()
    wanted = set(spec.attenuation.channels)
    total = 0.0
    for entry in anomaly.signature:
        name = channel_of(entry.channel, entry.mavlink_msg, entry.field)
        if name not in wanted or not (_finite(entry.expected) and _finite(entry.observed)):
            continue
        floor = spec.scale.get(entry.unit, 1.0) * 0.25
        expected = abs(entry.expected)
        if expected < floor:
            continue  # no commanded motion on this channel: sluggishness cannot show
        ratio = (expected - abs(entry.observed)) / expected
        total += math.sqrt(shares.get(name, 0.0)) * max(-1.0, min(1.0, ratio))
    return max(-1.0, min(1.0, total))


def signature_of(anomaly: Anomaly) -> Signature:
    spec = load_spec()
    shares, skipped = channel_shares(anomaly)
    member_of = {c: g.name for g in spec.group for c in g.channels}
    groups = {g.name: 0.0 for g in spec.group}
    for name, share in shares.items():
        groups[member_of.get(name, "other")] += share
    if not shares:
        return Signature(None, groups, "", skipped)

    vector = [math.sqrt(groups[g.name]) for g in spec.group]
    concentrated: dict[str, float] = {}
    together: dict[str, float] = {}
    deviations = _deviations(anomaly)
    for g in spec.group:
        if not g.single:
            continue
        present = [c for c in g.channels if c in shares or c in deviations]
        members = [shares.get(c, 0.0) for c in present]
        group_share = sum(members)
        n = len(members)
        weight = math.sqrt(group_share)
        # 0 when every output deviates alike, 1 when one output carries the whole group.
        concentrated[g.name] = ((max(members) / group_share - 1.0 / n) / (1.0 - 1.0 / n)
                                if group_share > 0 and n >= 2 else 0.0)
        # 1 when the outputs moved the same way (a push), 0 when they cancel (a torque).
        devs = [deviations[c] for c in present if c in deviations]
        spread = sum(abs(d) for d in devs)
        together[g.name] = abs(sum(devs)) / spread if spread > 0 and len(devs) >= 2 else 0.0
        vector.extend((concentrated[g.name] * weight, together[g.name] * weight))
    attenuation = _attenuation(anomaly, shares)
    vector.append(attenuation)
    norm = math.sqrt(sum(v * v for v in vector))
    unit = [v / norm for v in vector] if norm > 0 else None
    return Signature(unit, groups, _words(spec, anomaly, groups, concentrated=concentrated, together=together,
                                                         attenuation=attenuation), skipped)


def _deviations(anomaly: Anomaly) -> dict[str, float]:
    out: dict[str, float] = {}
    for entry in anomaly.signature:
        if _finite(entry.deviation):
            out[channel_of(entry.channel, entry.mavlink_msg, entry.field)] = entry.deviation
    return out


def _words(spec: SignatureSpec, anomaly: Anomaly, groups: dict[str, float], *, concentrated: dict[str, float],
           together: dict[str, float], attenuation: float) -> str:
    parts: list[str] = []
    for g in sorted(spec.group, key=lambda g: -groups[g.name]):
        if groups[g.name] < spec.text_share or not g.words:
            continue
        parts.append(g.words)
        if g.single:
            parts.append(g.single if concentrated.get(g.name, 0.0) >= 0.5 else g.spread)
        if g.common and together.get(g.name, 0.0) >= 0.7:
            parts.append(g.common)
        elif g.differential and together.get(g.name, 1.0) <= 0.3:
            parts.append(g.differential)
    if attenuation >= 0.3:
        parts.append(spec.attenuation.words)
    if anomaly.mode:
        parts.append(f"mode {anomaly.mode.lower()}")
    return " ".join(parts)


def describe(anomaly: Anomaly) -> str:
    """The anomaly in words, for a text search when the query is an anomaly."""
    return signature_of(anomaly).text
