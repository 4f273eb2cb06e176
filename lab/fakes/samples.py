"""Sample anomalies, as the detector writes them, built from a few (channel, expected, observed, share) rows.

Used by the agents' benches, the cue calibration and the tests: one typical anomaly per fault
(data/samples.toml), shaped as the taxonomy's patterns say, and jittered copies of it.
"""

import math
import random
import tomllib
from importlib.resources import files

import msgspec

from aura.common.channels import channel
from aura.common.schemas import Anomaly, SignatureEntry, StatusText, Telemetry

Row = tuple[str, float, float, float]  # channel, expected (SI), observed (SI), share of MD²


def entry(name: str, expected: float, observed: float) -> SignatureEntry:
    ch = channel(name)
    e, o = ch.as_mavlink(expected), ch.as_mavlink(observed)
    dev = (o - e + 180.0) % 360.0 - 180.0 if name == "heading" else o - e
    return SignatureEntry(channel=name, mavlink_msg=ch.mavlink_msg, field=ch.field, unit=ch.mavlink_unit,
                          expected=e, observed=o, deviation=dev)


def build(rows: list[Row], *, anomaly_id: str = "a-1", vehicle: str = "rov1", statustext: str | None = None,
          shares: bool = True, t: float = 12.0) -> Anomaly:
    window = []
    if statustext:
        window = [Telemetry(t=t - 2.0, statustext=[StatusText(t=t - 2.0, severity=4, text=statustext)])]
    total = sum(r[3] for r in rows) or 1.0
    return Anomaly(
        vehicle=vehicle, t=t, id=anomaly_id, onset_t=t - 2.0, detected_t=t, md2=40.0, threshold=20.0, dof=12,
        p_value=1e-4, contributions={r[0]: r[3] / total for r in rows} if shares else {},
        signature=[entry(r[0], r[1], r[2]) for r in rows], mode="STABILIZE", frame="vectored",
        window_real=window,
    )


DEG = math.pi / 180.0
_ANGLES = ("roll", "pitch", "yaw", "heading")


class _Sample(msgspec.Struct):
    rows: list[tuple[str, float, float, float]]


class _SamplesFile(msgspec.Struct):
    sample: dict[str, _Sample]


def _load() -> dict[str, list[Row]]:
    text = (files("aura.lab.fakes") / "data" / "samples.toml").read_text(encoding="utf-8")
    found = msgspec.convert(tomllib.loads(text), _SamplesFile)
    return {label: [(ch, e * DEG, o * DEG, s) if ch in _ANGLES else (ch, e, o, s) for ch, e, o, s in sample.rows]
            for label, sample in found.sample.items()}


# One typical anomaly per fault, shaped as the taxonomy's patterns describe them (data/samples.toml).
TYPICAL: dict[str, list[Row]] = _load()


def jittered(rows: list[Row], rng: random.Random, deviation: tuple[float, float] = (0.6, 1.4),
             share: tuple[float, float] = (0.5, 1.5)) -> list[Row]:
    """The rows with each deviation and each share scaled by a factor drawn from its range: the same pattern
    at another size, as another fault of the class would show it."""
    return [(ch, e, e + (o - e) * rng.uniform(*deviation), s * rng.uniform(*share)) for ch, e, o, s in rows]
