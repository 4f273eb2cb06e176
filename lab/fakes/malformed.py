"""Bad payloads for every AURA key, made to order: for the fuzz tests and `aura bench reliability`.

`malformed(payload_type, n, seed)` gives ``n`` payloads that the reader of that schema must reject (each is
checked to raise PayloadError): random bytes, empty ones, msgpack that is no map, a map with no schema, another
schema or major version, a valid payload cut short, one with a field of the wrong type or out of range, text of
a megabyte, nesting deeper than any payload has. `extreme(payload_type, n, seed)` gives valid payloads at the
edges (NaN and infinities where a float is free, the longest identifiers allowed), which a service must handle
without a traceback. `TARGETS` says which key each service reads with which schema.
"""

import copy
import math
import random
from collections.abc import Iterator
from typing import Any

import msgspec

from aura.common.keys import Keys
from aura.common.schemas import (
    Anomaly,
    Characterisation,
    Control,
    Diagnosis,
    DiagnosisAck,
    DialogTurn,
    Envelope,
    PayloadError,
    RootCause,
    SearchQuery,
    SignatureEntry,
    Telemetry,
    decode,
    encode,
    to_builtins,
)

_pack = msgspec.msgpack.Encoder()


def _anomaly() -> Anomaly:
    return Anomaly(id="fuzz-anomaly", onset_t=10.0, detected_t=10.5, md2=40.0, threshold=20.0, dof=4, p_value=0.001,
                   contributions={"roll": 0.5, "depth": 0.5},
                   signature=[SignatureEntry(channel="depth", mavlink_msg="GLOBAL_POSITION_INT", field="relative_alt",
                                             unit="mm", expected=-1000.0, observed=-1500.0, deviation=-500.0)])


def valid(payload_type: type[Envelope]) -> Envelope:
    """A small valid payload of each schema, the seed the bad ones are grown from."""
    made: dict[type[Envelope], Envelope] = {
        Telemetry: Telemetry(t=1.0),
        Anomaly: _anomaly(),
        Characterisation: Characterisation(anomaly=_anomaly(), text="fuzz", backend="rules (deterministic)"),
        DialogTurn: DialogTurn(session="fuzz-session", turn=1, who="operator", kind="context", text="fuzz"),
        Diagnosis: Diagnosis(session="fuzz-session", anomaly=_anomaly(),
                             root_cause=RootCause(label="tether_snag", text="fuzz")),
        DiagnosisAck: DiagnosisAck(session="fuzz-session", stored=True),
        Control: Control(command="nominal", nominal=True),
        SearchQuery: SearchQuery(text="fuzz"),
    }
    return made[payload_type]


_ODD_VALUES: tuple[Any, ...] = (None, -1, -1e308, 1e308, math.nan, math.inf, "", "x" * 300, [], {}, True,
                                2**63, [1, 2, 3], {"a": 1}, b"\x00\xff")


def _paths(obj: Any, prefix: tuple[Any, ...] = ()) -> Iterator[tuple[Any, ...]]:
    if isinstance(obj, dict):
        for key, value in obj.items():
            yield (*prefix, key)
            yield from _paths(value, (*prefix, key))
    elif isinstance(obj, list):
        for i, value in enumerate(obj):
            yield (*prefix, i)
            yield from _paths(value, (*prefix, i))


def _set(obj: Any, path: tuple[Any, ...], value: Any) -> None:
    for step in path[:-1]:
        obj = obj[step]
    obj[path[-1]] = value


def _candidate(rng: random.Random, base: dict[str, Any], schema: str, kind: int) -> bytes:
    good = _pack.encode(base)
    if kind == 0:
        return rng.randbytes(rng.randrange(1, 300))
    if kind == 1:
        return b""
    if kind == 2:
        return _pack.encode(rng.choice([7, "aura", [1, 2], 3.5, None, True]))
    if kind == 3:
        return _pack.encode({k: v for k, v in base.items() if k != "schema"})
    if kind == 4:
        name, _, major = schema.rpartition("/")
        other = rng.choice([f"{name}/{int(major) + 1}", "aura.other/1", "", name, f"{name}/x"])
        return _pack.encode({**base, "schema": other})
    if kind == 5:
        return good[:rng.randrange(1, len(good))]
    if kind == 6:
        return _pack.encode({**base, "text": "y" * 1_000_000, "session": "z" * 100_000, "id": "i" * 100_000})
    if kind == 7:
        shallow = _pack.encode({**{k: v for k, v in base.items() if k != "values"}, "values": 0})
        return shallow[:-1] + b"\x91" * rng.randrange(200, 100_000) + b"\x01"  # [[[...[1]...]]], by hand
    mutated = msgspec.msgpack.decode(good)
    for _ in range(rng.randrange(1, 4)):
        paths = [p for p in _paths(mutated) if p != ("schema",)]
        _set(mutated, rng.choice(paths), copy.deepcopy(rng.choice(_ODD_VALUES)))
    try:
        return _pack.encode(mutated)
    except (OverflowError, TypeError):
        return good[:-1]


def malformed(payload_type: type[Envelope], n: int, seed: int = 0) -> Iterator[bytes]:
    """``n`` payloads that ``decode(data, payload_type)`` refuses, of every kind in turn."""
    rng = random.Random(seed)
    base: dict[str, Any] = to_builtins(valid(payload_type))
    made = 0
    kind = 0
    while made < n:
        # every kind in turn, half of them mutations; a megabyte of text only once in a hundred
        which = kind % 9 if kind % 18 < 9 else 8
        data = _candidate(rng, base, payload_type.SCHEMA, 8 if which == 6 and kind % 100 != 6 else which)
        kind += 1
        try:
            decode(data, payload_type)
        except (PayloadError, RecursionError):  # RecursionError: how readers before the fix refused deep nesting
            made += 1
            yield data


def extreme(payload_type: type[Envelope], n: int, seed: int = 0) -> Iterator[bytes]:
    """``n`` valid payloads at the edges: non-finite numbers where a float is unconstrained, long identifiers."""
    rng = random.Random(seed)
    for i in range(n):
        payload = valid(payload_type)
        odd = rng.choice([math.nan, math.inf, -math.inf, 1e308])
        anomaly = getattr(payload, "anomaly", payload if isinstance(payload, Anomaly) else None)
        if isinstance(anomaly, Anomaly):
            anomaly.id = f"fuzz-{i}-" + "a" * rng.randrange(0, 180)
            anomaly.contributions = {"roll": odd, "depth": 0.5}
            anomaly.signature[0].observed = odd
            anomaly.signature[0].deviation = odd
        if hasattr(payload, "session"):
            payload.session = f"fuzz-{i}-" + "s" * rng.randrange(0, 180)
        data = encode(payload)
        decode(data, payload_type)  # what it promises: each one valid
        yield data


def targets(keys: Keys) -> dict[str, list[tuple[str, type[Envelope]]]]:
    """Each service's subscribed keys (a concrete key for wildcards) and the schema it reads there."""
    return {
        "twin": [(keys.telemetry_real, Telemetry)],
        "detector": [(keys.telemetry_real, Telemetry), (keys.telemetry_twin, Telemetry),
                     (keys.detector_control, Control)],
        "agent_a": [(keys.anomaly, Anomaly), (keys.dialog_agent("fuzz-session"), DialogTurn)],
        "agent_b": [(keys.characterisation, Characterisation), (keys.dialog_operator("fuzz-session"), DialogTurn),
                    (keys.diagnosis_ack("fuzz-session"), DiagnosisAck)],
        "memory": [(keys.diagnosis, Diagnosis)],
    }


def flood(session: Any, key: str, payloads: Iterator[bytes]) -> int:
    """Publish every payload on ``key`` through a Zenoh session (reliable, blocking: none lost on the way)."""
    import zenoh  # only here: the generators above are pure

    sent = 0
    with session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK) as publisher:
        for data in payloads:
            publisher.put(data)
            sent += 1
    return sent
