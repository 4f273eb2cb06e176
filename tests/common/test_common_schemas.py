"""aura.common.schemas: every payload round-trips; every bad payload is a PayloadError that says why."""

import ast
import math
from pathlib import Path
from typing import Any

import msgspec
import pytest

from aura.common import schemas
from aura.common.schemas import (
    PAYLOADS,
    Anomaly,
    CharacterisationSummary,
    CheckAnswer,
    Confirmation,
    Control,
    DialogTurn,
    Envelope,
    Gate,
    Hypothesis,
    PayloadError,
    Reading,
    RetrievedCase,
    RootCause,
    SearchHit,
    SignatureEntry,
    StatusText,
    SuspectedCause,
    Telemetry,
    TracePoint,
    decode,
    encode,
    from_builtins,
    schema_of,
    to_builtins,
)

REPO = Path(__file__).resolve().parents[2]


def telemetry(t: float = 12.5, seq: int = 3, source: str = "real") -> Telemetry:
    return Telemetry(
        vehicle="rov7",
        t=t,
        seq=seq,
        source=source,  # type: ignore[arg-type]
        mode="STABILIZE",
        mode_number=0,
        armed=True,
        frame="vectored",
        values={
            "depth": Reading(value=2.25, msg="GLOBAL_POSITION_INT", field="relative_alt", unit="m", age=0.1),
            "heading": Reading(value=1.5, msg="VFR_HUD", field="heading", unit="rad"),
            "servo3": Reading(value=1620.0, msg="SERVO_OUTPUT_RAW", field="servo3_raw", unit="us", age=0.02),
        },
        statustext=[StatusText(t=11.0, severity=4, text="Leak Detected")],
    )


def anomaly() -> Anomaly:
    return Anomaly(
        vehicle="rov7",
        t=40.0,
        seq=1,
        id="rov7-40.0",
        onset_t=38.5,
        detected_t=40.0,
        md2=31.2,
        threshold=16.8,
        dof=6,
        p_value=0.0001,
        contributions={"servo3": 0.7, "yaw_rate": 0.3},
        signature=[
            SignatureEntry(channel="servo3", mavlink_msg="SERVO_OUTPUT_RAW", field="servo3_raw", unit="us",
                           expected=1500.0, observed=1620.0, deviation=120.0),
        ],
        mode="STABILIZE",
        frame="vectored",
        gated=[Gate(reason="settling", since=0.0, until=5.0)],
        trace=[TracePoint(38.0, 4.0), TracePoint(40.0, 31.2)],
        window_real=[telemetry(38.0, 1)],
        window_twin=[telemetry(38.0, 1, "twin")],
    )


def dialog_turn() -> DialogTurn:
    return DialogTurn(
        t=41.0, seq=2, session="s-1", turn=1, who="agent", kind="hypotheses", text="Two causes fit.",
        hypotheses=[Hypothesis(label="thruster_degradation", probability=0.6, evidence=["servo3 high"],
                               sources=["BR t/2248"], test="motor_test")],
        check="motor_test", backend="rules (deterministic)",
    )


def samples() -> list[Envelope]:
    """One populated payload of every type in PAYLOADS."""
    first = CharacterisationSummary(text="servo3 works harder", backend="rules (deterministic)",
                                    suspected=SuspectedCause(label="thruster_degradation", confidence=0.5),
                                    check="motor_test")
    return [
        telemetry(),
        anomaly(),
        schemas.Characterisation(
            t=40.5, seq=1, anomaly=anomaly(), text="Thruster 3 works harder than the twin's.",
            symptoms=["servo3 above twin"], suspected=SuspectedCause(label="thruster_degradation", confidence=0.7),
            check="motor_test", retrieved=[RetrievedCase(case_id="c1", label="thruster_failure", score=0.8,
                                                         lesson="look at the motor test")],
            backend="ollama", model="qwen2.5:3b", elapsed_ms=812.0, session="s-1",
        ),
        dialog_turn(),
        DialogTurn(t=42.0, session="s-1", turn=2, who="operator", kind="answer",
                   answer=CheckAnswer(check="motor_test", value="one_weak")),
        DialogTurn(t=43.0, session="s-1", turn=3, who="operator", kind="confirm",
                   confirm=Confirmation(label="weed_on_shaft", description="weed wound on thruster 3", new=True)),
        schemas.Diagnosis(
            t=44.0, session="s-1", anomaly=anomaly(),
            root_cause=RootCause(label="thruster_degradation", text="weed on thruster 3"), turns=3,
            first_characterisation=first, corrected_characterisation="servo3 high means a weak thruster",
            transcript=[dialog_turn()],
        ),
        schemas.Diagnosis(t=44.0, session="s-2", anomaly=anomaly(), false_alarm=True),
        schemas.DiagnosisAck(t=44.0, session="s-1", case_id="c9", stored=True),
        Control(t=45.0, command="nominal", nominal=False),
        Control(t=45.0, command="false_alarm", anomaly_id="rov7-40.0", by="agent_b"),
        schemas.SearchQuery(t=46.0, anomaly=anomaly(), k=5, filters={"frame": "vectored"}),
        schemas.SearchQuery(t=46.0, text="thruster 3 weak"),
        schemas.SearchResult(t=46.1, hits=[SearchHit(id="c1", score=0.9, payload={"label": "x", "n": [1, 2]})],
                             elapsed_ms=3.5),
    ]


def ids(payload: Envelope) -> str:
    return f"{type(payload).__name__}-{getattr(payload, 'kind', getattr(payload, 'command', ''))}"


def test_samples_cover_every_payload_type() -> None:
    assert {type(p) for p in samples()} == set(PAYLOADS)


@pytest.mark.parametrize("payload", samples(), ids=ids)
def test_round_trip(payload: Envelope) -> None:
    data = encode(payload)
    assert isinstance(data, bytes)
    back = decode(data, type(payload))
    assert back == payload
    assert back.schema == type(payload).SCHEMA
    assert schema_of(data) == type(payload).SCHEMA


@pytest.mark.parametrize("payload", samples(), ids=ids)
def test_wire_format_is_a_plain_msgpack_map_with_the_envelope(payload: Envelope) -> None:
    """What an outside Zenoh client with any msgpack library reads (decoded without a schema)."""
    raw = msgspec.msgpack.decode(encode(payload))
    assert isinstance(raw, dict)
    assert raw["schema"] == type(payload).SCHEMA
    assert {"vehicle", "t", "seq"} <= set(raw)
    assert isinstance(raw["t"], float)


@pytest.mark.parametrize("payload", samples(), ids=ids)
def test_builtins_round_trip(payload: Envelope) -> None:
    assert from_builtins(to_builtins(payload), type(payload)) == payload


def test_schema_names_are_versioned_and_unique() -> None:
    names = [p.SCHEMA for p in PAYLOADS]
    for name in names:
        stem, _, major = name.rpartition("/")
        assert stem.startswith("aura.")
        assert major.isdigit()
    # aura.search/1 carries both a query and a result, told apart by `kind`.
    assert len(set(names)) == len(names) - 1


def test_default_envelope() -> None:
    payload = Telemetry()
    assert payload.schema == "aura.telemetry/1"
    assert (payload.vehicle, payload.t, payload.seq) == ("rov1", 0.0, 0)
    assert payload.get("depth") is None
    assert telemetry().get("depth") == 2.25


def raw(**fields: Any) -> bytes:
    return msgspec.msgpack.encode(fields)


GOOD_TELEMETRY: dict[str, Any] = {"schema": "aura.telemetry/1", "vehicle": "rov1", "t": 1.0, "seq": 1}
GOOD_TURN: dict[str, Any] = {"schema": "aura.dialog/1", "t": 1.0, "session": "s", "turn": 1}

_NOT_A_FALSE_ALARM = {**to_builtins(schemas.Diagnosis(t=1.0, session="s", anomaly=anomaly(), false_alarm=True)),
                      "false_alarm": False}

BAD: list[tuple[str, bytes, type[Envelope], tuple[str, ...]]] = [
    ("not msgpack", b"\xc1\xc1\xc1", Telemetry, ("not an AURA payload", "malformed")),
    ("empty", b"", Telemetry, ("not an AURA payload", "truncated")),
    ("not a map", msgspec.msgpack.encode([1, 2, 3]), Telemetry, ("not an AURA payload",)),
    ("no schema", raw(t=1.0, vehicle="rov1"), Telemetry, ("not an AURA payload", "schema")),
    ("schema not text", raw(schema=7, t=1.0), Telemetry, ("not an AURA payload", "schema")),
    ("wrong schema name", encode(Control(command="nominal", nominal=True)), Telemetry,
     ("expected a aura.telemetry/1", "aura.control/1")),
    ("unknown major version", raw(**{**GOOD_TELEMETRY, "schema": "aura.telemetry/2"}), Telemetry,
     ("unsupported major version", "aura.telemetry/2")),
    ("no version", raw(**{**GOOD_TELEMETRY, "schema": "aura.telemetry"}), Telemetry, ("aura.telemetry",)),
    ("missing required field", raw(schema="aura.anomaly/1", t=1.0, onset_t=1.0, detected_t=1.0, md2=1.0,
                                   threshold=1.0, dof=1, p_value=0.5), Anomaly, ("missing required field", "id")),
    ("wrong type", raw(**{**GOOD_TELEMETRY, "armed": "yes"}), Telemetry, ("$.armed", "bool")),
    ("wrong nested type", raw(**{**GOOD_TELEMETRY, "values": {"depth": {"value": "deep", "msg": "m", "field": "f",
                                                                         "unit": "m"}}}),
     Telemetry, ("$.values", ".value", "float")),
    ("NaN t", raw(**{**GOOD_TELEMETRY, "t": math.nan}), Telemetry, ("$.t",)),
    ("infinite t", raw(**{**GOOD_TELEMETRY, "t": math.inf}), Telemetry, ("finite",)),
    ("negative t", raw(**{**GOOD_TELEMETRY, "t": -1.0}), Telemetry, ("$.t", ">= 0")),
    ("negative seq", raw(**{**GOOD_TELEMETRY, "seq": -1}), Telemetry, ("$.seq",)),
    ("unknown source", raw(**{**GOOD_TELEMETRY, "source": "dream"}), Telemetry, ("$.source",)),
    ("answer without an answer", raw(**GOOD_TURN, who="operator", kind="answer"), DialogTurn,
     ("answer turn needs the check",)),
    ("confirm without a label", raw(**GOOD_TURN, who="operator", kind="confirm"), DialogTurn,
     ("confirm turn needs",)),
    ("operator speaking as agent", raw(**GOOD_TURN, who="operator", kind="hypotheses"), DialogTurn,
     ("operator turns are", "'hypotheses'")),
    ("agent answering", raw(**GOOD_TURN, who="agent", kind="confirm", confirm={"label": "x"}), DialogTurn,
     ("agent turns are",)),
    ("unknown kind", raw(**GOOD_TURN, who="agent", kind="shrug"), DialogTurn, ("$.kind",)),
    ("new cause without description", raw(**GOOD_TURN, who="operator", kind="confirm",
                                          confirm={"label": "weed", "new": True}), DialogTurn, ("description",)),
    ("label not a label", raw(**GOOD_TURN, who="agent", kind="hypotheses",
                              hypotheses=[{"label": "Thruster 3!", "probability": 0.5}]), DialogTurn, ("label",)),
    ("probability above one", raw(**GOOD_TURN, who="agent", kind="hypotheses",
                                  hypotheses=[{"label": "unknown", "probability": 1.5}]), DialogTurn,
     ("probability", "<= 1")),
    ("diagnosis without root cause", msgspec.msgpack.encode(_NOT_A_FALSE_ALARM), schemas.Diagnosis,
     ("not a false alarm needs its confirmed root cause",)),
    ("nominal without a value", raw(schema="aura.control/1", t=1.0, command="nominal"), Control,
     ("nominal command says on",)),
    ("false alarm without an anomaly", raw(schema="aura.control/1", t=1.0, command="false_alarm"), Control,
     ("names the anomaly id",)),
    ("unknown command", raw(schema="aura.control/1", t=1.0, command="explode"), Control, ("$.command",)),
    ("query without anomaly or text", raw(schema="aura.search/1", t=1.0, k=3), schemas.SearchQuery,
     ("needs an anomaly or a text",)),
    ("query k out of range", raw(schema="aura.search/1", t=1.0, text="x", k=0), schemas.SearchQuery, ("$.k",)),
]


@pytest.mark.parametrize(("data", "payload_type", "words"), [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_bad_payload_is_a_payload_error_naming_the_problem(
    data: bytes, payload_type: type[Envelope], words: tuple[str, ...]
) -> None:
    with pytest.raises(PayloadError) as caught:
        decode(data, payload_type)
    message = str(caught.value)
    for word in words:
        assert word in message, f"{word!r} not in {message!r}"
    assert isinstance(caught.value, ValueError)


def test_a_bad_payload_leaves_the_codec_usable() -> None:
    with pytest.raises(PayloadError):
        decode(b"\xc1", Telemetry)
    assert decode(encode(telemetry()), Telemetry) == telemetry()


def test_unknown_fields_are_ignored_within_a_major_version() -> None:
    original = anomaly()
    newer = to_builtins(original)
    newer["added_in_1_7"] = {"anything": [1, 2, 3]}
    newer["signature"][0]["confidence"] = 0.9
    newer["window_real"][0]["values"]["depth"]["quality"] = "good"
    newer["window_real"][0]["new_top_level"] = "x"
    assert decode(msgspec.msgpack.encode(newer), Anomaly) == original


def test_from_builtins_rejects_a_bad_record() -> None:
    with pytest.raises(PayloadError, match=r"aura\.control/1"):
        from_builtins({"command": "nominal"}, Control)


def test_constructing_an_invalid_payload_fails_too() -> None:
    with pytest.raises(ValueError, match="answer turn"):
        DialogTurn(session="s", turn=1, who="operator", kind="answer")
    with pytest.raises(ValueError, match="finite"):
        Telemetry(t=math.inf)


SERIALISERS = {"dill", "cloudpickle", "shelve", "marshal", "jsonpickle"}
PICKLING = {"dump", "dumps", "load", "loads", "Pickler", "Unpickler"}


def _pickling(text: str, name: str) -> list[str]:
    """Uses of pickle (or its cousins) to serialise; naming ``pickle.UnpicklingError`` to catch it is fine."""
    found: list[tuple[int, str]] = []
    try:
        tree = ast.parse(text, filename=name)
    except SyntaxError:
        return []  # a file someone is in the middle of writing; ruff reports it
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names if a.name.split(".")[0] in SERIALISERS]
        elif isinstance(node, ast.ImportFrom) and node.module:
            top = node.module.split(".")[0]
            if top in SERIALISERS or (top in {"pickle", "_pickle"} and {a.name for a in node.names} & PICKLING):
                found.append((node.lineno, node.module))
        elif (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
              and node.value.id in {"pickle", "_pickle", "cPickle"} and node.attr in PICKLING):
            found.append((node.lineno, f"pickle.{node.attr}"))
    return [f"{name}:{line} {what}" for line, what in found]


def test_no_pickle_anywhere() -> None:
    assert _pickling("import pickle\nx = pickle.dumps(1)\n", "x.py") == ["x.py:2 pickle.dumps"]
    assert _pickling("from pickle import loads\n", "x.py") == ["x.py:1 pickle"]
    assert _pickling("import dill\n", "x.py") == ["x.py:1 dill"]
    assert _pickling("import pickle\nE = pickle.UnpicklingError\n", "x.py") == []
    sources = [p for folder in ("common", "services", "sim", "cli") for p in (REPO / folder).rglob("*.py")]
    assert any(p.name == "schemas.py" for p in sources)
    offenders = [hit for p in sources for hit in _pickling(p.read_text(encoding="utf-8"), str(p.relative_to(REPO)))]
    assert offenders == []


def test_text_and_identifiers_have_limits_said_to_the_sender() -> None:
    from aura.common.schemas import (
        DESCRIPTION_MAX,
        OPERATOR_TEXT_MAX,
        Confirmation,
        DialogTurn,
        PayloadError,
        checked,
        decode,
        to_builtins,
    )

    with pytest.raises(ValueError, match="more than the 2000 allowed"):  # built in code: at once
        DialogTurn(session="s1", turn=1, who="operator", kind="context", text="x" * (OPERATOR_TEXT_MAX + 1))
    raw = to_builtins(DialogTurn(session="s1", turn=1, who="operator", kind="context", text="x"))
    raw["text"] = "x" * 10_000_000  # the 10 MB turn of a sender that builds its payloads by hand
    with pytest.raises(PayloadError, match="more than the 2000 allowed"):
        decode(msgspec.msgpack.encode(raw), DialogTurn)
    ok = DialogTurn(session="s1", turn=1, who="operator", kind="context", text="x" * OPERATOR_TEXT_MAX)
    assert checked(ok) == ok
    agent = DialogTurn(session="s1", turn=1, who="agent", kind="question", text="x" * 5000)
    assert checked(agent) == agent  # an agent's turn may be longer
    described = DialogTurn(session="s1", turn=1, who="operator", kind="confirm", text="new",
                           confirm=Confirmation(label="lost_weight", description="d" * (DESCRIPTION_MAX + 1),
                                                new=True))
    with pytest.raises(PayloadError, match="500"):
        checked(described)
    with pytest.raises(PayloadError, match="200"):
        checked(DialogTurn(session="s" * 201, turn=1, who="operator", kind="context", text="x"))
    with pytest.raises(ValueError, match="AURA's own word"):
        Confirmation(label="false_alarm", description="nothing", new=True)
    assert Confirmation(label="unknown").label == "unknown"  # confirming 'unknown' is still allowed, not teaching it
