"""Every AURA payload schema, defined once, and the msgpack codec that reads and writes them.

Each payload is a msgpack map with an envelope (``schema``, ``vehicle``, ``t``, ``seq``). ``schema`` is
the schema's name and major version; a reader rejects another major version with a clear message.
Fields may be added within a major version: readers ignore fields they do not know.
"""

import math
import zlib
from typing import Annotated, Any, ClassVar, Literal, TypeVar

import msgspec

NonNegative = Annotated[float, msgspec.Meta(ge=0.0)]
Probability = Annotated[float, msgspec.Meta(ge=0.0, le=1.0)]
Count = Annotated[int, msgspec.Meta(ge=0)]
Name = Annotated[str, msgspec.Meta(min_length=1, max_length=200)]
Label = Annotated[str, msgspec.Meta(pattern=r"^[a-z][a-z0-9_]{0,63}$")]
# Sizes past which text is a broken or hostile sender, not a person: said to the sender as a PayloadError.
OPERATOR_TEXT_MAX = 2000  # characters of an operator's turn: a few paragraphs typed on a tether
DESCRIPTION_MAX = 500  # characters of a new cause's description, in the operator's words
# What AURA's own services write (an agent's turn, a lesson, a transcript) is not limited here: a limit a
# writer trips over would lose a confirmed diagnosis; what they carry of the operator's words is.
Description = Annotated[str, msgspec.Meta(max_length=DESCRIPTION_MAX)]
# Labels AURA itself gives meaning to: never a cause an operator can teach.
RESERVED_LABELS = frozenset({"false_alarm", "unknown"})


class PayloadError(ValueError):
    """A payload that cannot be read: not msgpack, another schema, another major version, or invalid."""


class Envelope(msgspec.Struct, kw_only=True):
    SCHEMA: ClassVar[str] = ""
    schema: str = ""
    vehicle: Name = "rov1"
    t: NonNegative = 0.0
    seq: Count = 0

    def __post_init__(self) -> None:
        if not self.schema:
            self.schema = self.SCHEMA
        if not math.isfinite(self.t):
            raise ValueError("t must be a finite vehicle time in seconds")


# --- aura.telemetry/1 --------------------------------------------------------------------------------


class Reading(msgspec.Struct, kw_only=True):
    """One value in SI units, with the MAVLink message and field it came from and its age."""

    value: float
    msg: str
    field: str
    unit: str
    age: NonNegative = 0.0


class StatusText(msgspec.Struct, kw_only=True):
    t: NonNegative
    severity: Annotated[int, msgspec.Meta(ge=0, le=7)]
    text: str


class Telemetry(Envelope, kw_only=True):
    SCHEMA: ClassVar[str] = "aura.telemetry/1"
    source: Literal["real", "twin"] = "real"
    mode: str | None = None  # ArduSub mode name, e.g. "STABILIZE"
    mode_number: int | None = None  # HEARTBEAT.custom_mode
    armed: bool | None = None
    frame: str | None = None  # "vectored" or "vectored_6dof" where known
    link: Literal["ok", "silent"] = "ok"
    values: dict[str, Reading] = {}
    statustext: list[StatusText] = []
    reanchored: bool = False  # twin only: this sample re-anchored to the real state
    # Twin only: state channels it took from the real sample on this sample without re-anchoring (the
    # heading or depth of a stick just released, whose target the real autopilot captured).
    adopted: list[str] = []

    def get(self, name: str) -> float | None:
        reading = self.values.get(name)
        return None if reading is None else reading.value


# --- aura.anomaly/1 ----------------------------------------------------------------------------------


class SignatureEntry(msgspec.Struct, kw_only=True):
    """One deviation in the vehicle's own terms, e.g. SERVO_OUTPUT_RAW.servo3_raw in µs."""

    channel: str
    mavlink_msg: str
    field: str
    unit: str
    expected: float
    observed: float
    deviation: float  # observed - expected, in `unit`, angle-aware


class HeldVelocity(msgspec.Struct, kw_only=True):
    """What the hold test saw: the vehicle's own settled velocity under unchanged sticks, before and now (m/s),
    and the horizontal thruster outputs over the same spans (µs; empty when the vehicle did not report them)."""

    surge_before: float
    sway_before: float
    surge_now: float
    sway_now: float
    outputs_before: dict[str, float] = {}
    outputs_now: dict[str, float] = {}
    outputs_spread: dict[str, float] = {}  # each output's standard deviation over the baseline (µs)


class DepthsApart(msgspec.Struct, kw_only=True):
    """What the depths test saw of a vehicle's two water-pressure sensors (SCALED_PRESSURE, SCALED_PRESSURE2): each
    one's pressure over the baseline and now (Pa), their difference's step in units of its standard error (`z`) and
    its spread per sample over the baseline (Pa), the reported depth over the same spans (m), and why both count as
    water sensors: each one's pressure per metre of reported depth over the dive (Pa/m) and the depths it spanned
    (m)."""

    first_before: float
    first_now: float
    second_before: float
    second_now: float
    z: float
    spread: float
    depth_before: float
    depth_now: float
    first_per_m: float
    second_per_m: float
    span_m: float


class FieldStep(msgspec.Struct, kw_only=True):
    """What the compass test saw: the strength of the magnetic field the compass reads over the baseline and now
    (T), the step in units of its standard error (`z`), and its spread per sample over the baseline (T)."""

    before: float
    now: float
    z: float
    spread: float


class Gate(msgspec.Struct, kw_only=True):
    """A stretch during which detection was held off, and why."""

    reason: Literal["disarmed", "motor_detect", "settling", "surface", "link_silent", "no_partner", "sticks_unseen"]
    since: NonNegative
    until: NonNegative | None = None


class TracePoint(msgspec.Struct, array_like=True):
    t: float
    md2: float


AnomalyTest = Literal["residual", "hold", "outputs", "depths", "compass"]  # which test raised an anomaly


class Anomaly(Envelope, kw_only=True):
    SCHEMA: ClassVar[str] = "aura.anomaly/1"
    id: Name
    onset_t: NonNegative
    detected_t: NonNegative
    md2: NonNegative
    threshold: NonNegative
    dof: Annotated[int, msgspec.Meta(ge=1)]
    p_value: Probability
    contributions: dict[str, float] = {}  # each channel's share of MD², summing to 1
    signature: list[SignatureEntry] = []
    mode: str | None = None
    frame: str | None = None
    gated: list[Gate] = []
    # Which test raised it: the twin residual's MD², or the hold test (the settled velocity changed under
    # unchanged sticks; md2, threshold and dof are then the hold test's, and `held` says what changed), or the
    # outputs test (the autopilot's thruster outputs stepped from where they settled; md2 and threshold its own,
    # dof the outputs', the shares the outputs'), or the depths test (two water-pressure sensors parted: md2 and
    # threshold its own, squared; `depths` says how), or the compass test (the field's strength stepped: md2 and
    # threshold its own, squared; `field` says how).
    test: AnomalyTest = "residual"
    held: HeldVelocity | None = None
    depths: DepthsApart | None = None  # on any event of a vehicle with two water-pressure sensors, once reckoned
    field: FieldStep | None = None  # on any event of a vehicle that reports its compass's field, once reckoned
    trace: list[TracePoint] = []  # MD² around onset, for plots
    window_real: list[Telemetry] = []
    window_twin: list[Telemetry] = []


# --- aura.characterisation/1 -------------------------------------------------------------------------


class SuspectedCause(msgspec.Struct, kw_only=True):
    label: Label
    confidence: Probability


class RetrievedCase(msgspec.Struct, kw_only=True):
    case_id: Name
    label: Label
    score: float
    lesson: str = ""
    overturned: Label | None = None  # the cause the agents led with there and the operator overturned
    # the probability that the anomaly at hand has this case's cause, from the similarity (reasoning.alike)
    alike: Annotated[float, msgspec.Meta(ge=0.0, le=1.0)] | None = None


class LabelModel(msgspec.Struct, kw_only=True):
    """What memory's confirmed cases taught of one cause: log-weights on the rules' cues, added to the
    taxonomy's own (the whole pattern for a cause the taxonomy does not know). See aura.reasoning.label_models."""

    label: Label
    cases: Annotated[int, msgspec.Meta(ge=0)] = 0  # the confirmed cases of this label it was fitted on
    weights: dict[str, float] = {}  # cue -> log-weight change
    learned: bool = False  # a cause outside the taxonomy
    # a cause outside the taxonomy: what the pilot found on the catalogue's checks on its cases (check -> answer)
    findings: dict[str, str] = {}
    # a cause outside the taxonomy: how far its cases show the same cues (1: one case, or all alike)
    agreement: Annotated[float, msgspec.Meta(ge=0.0, le=1.0)] = 1.0


class Characterisation(Envelope, kw_only=True):
    SCHEMA: ClassVar[str] = "aura.characterisation/1"
    anomaly: Anomaly
    text: str
    symptoms: list[str] = []
    suspected: SuspectedCause | None = None
    check: str | None = None  # a check-catalogue id that would confirm the suspected cause
    retrieved: list[RetrievedCase] = []
    backend: Name  # "ollama", or "rules (deterministic)"
    model: str | None = None
    elapsed_ms: NonNegative = 0.0
    # The vehicle's dialog session that was open when this anomaly came: it joins it as new evidence.
    session: str | None = None
    models: list[LabelModel] = []  # what memory's cases taught of each cause, as memory's reply carried it


class CharacterisationSummary(msgspec.Struct, kw_only=True):
    """Agent A's first word on an anomaly, kept in the diagnosis without the anomaly twice."""

    text: str
    suspected: SuspectedCause | None = None
    check: str | None = None
    backend: str = ""


# --- aura.dialog/1 -----------------------------------------------------------------------------------

AGENT_KINDS = ("hypotheses", "question", "conclusion")
OPERATOR_KINDS = ("answer", "context", "challenge", "confirm", "reject", "false_alarm")
DialogKind = Literal["hypotheses", "question", "conclusion", "answer", "context", "challenge", "confirm",
                     "reject", "false_alarm"]


class Hypothesis(msgspec.Struct, kw_only=True):
    label: Label
    probability: Probability
    evidence: list[str] = []
    sources: list[str] = []
    test: str | None = None  # a check-catalogue id


class CheckAnswer(msgspec.Struct, kw_only=True):
    check: Name
    value: Name


class Confirmation(msgspec.Struct, kw_only=True):
    """The operator's confirmed cause: a taxonomy label, or a new one with its description."""

    label: Label
    description: Description | None = None
    new: bool = False

    def __post_init__(self) -> None:
        if self.new and not self.description:
            raise ValueError("a new cause needs a description in the operator's words")
        _not_reserved(self.label, self.new)


def _not_reserved(label: str, new: bool) -> None:
    if new and label in RESERVED_LABELS:
        raise ValueError(f"{label!r} is AURA's own word, not a cause to learn (say 'false alarm', or confirm "
                         "a cause in other words)")


def _at_most(text: str, limit: int, what: str) -> None:
    if len(text) > limit:
        raise ValueError(f"{what} is {len(text)} characters long, more than the {limit} allowed")


class DialogTurn(Envelope, kw_only=True):
    SCHEMA: ClassVar[str] = "aura.dialog/1"
    session: Name
    turn: Count
    who: Literal["agent", "operator"]
    kind: DialogKind
    text: str = ""
    hypotheses: list[Hypothesis] = []
    check: str | None = None  # the check the agent asks for
    answer: CheckAnswer | None = None  # the operator's answer to a check
    confirm: Confirmation | None = None
    backend: str | None = None
    attachments: list[str] = []  # files worth looking at, e.g. the residual plot
    # The anomaly ids an agent turn brings into its session (the one it opens on, or one joining it): every
    # anomaly published is accounted for in some session's turns.
    anomalies: list[str] = []
    # An agent turn that answers an operator turn it could not take (unreadable, for an unknown or a concluded
    # session): that turn's number, so that its sender stops resending it; the text says why.
    refused: Count | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        allowed = AGENT_KINDS if self.who == "agent" else OPERATOR_KINDS
        if self.kind not in allowed:
            raise ValueError(f"{self.who} turns are {', '.join(allowed)}; not {self.kind!r}")
        if self.kind == "answer" and self.answer is None:
            raise ValueError("an answer turn needs the check and its catalogue value")
        if self.kind == "confirm" and self.confirm is None:
            raise ValueError("a confirm turn needs the confirmed label")
        if self.who == "operator":
            _at_most(self.text, OPERATOR_TEXT_MAX, "the operator's text")


# --- aura.diagnosis/1 --------------------------------------------------------------------------------


class RootCause(msgspec.Struct, kw_only=True):
    label: Label
    text: str
    description: Description | None = None
    new: bool = False  # the taxonomy did not know this cause

    def __post_init__(self) -> None:
        _not_reserved(self.label, self.new)


class Diagnosis(Envelope, kw_only=True):
    SCHEMA: ClassVar[str] = "aura.diagnosis/1"
    session: Name
    anomaly: Anomaly
    root_cause: RootCause | None = None
    confirmed_by: str = "operator"
    turns: Count = 0
    first_characterisation: CharacterisationSummary | None = None
    corrected_characterisation: str = ""  # the lesson
    transcript: list[DialogTurn] = []
    false_alarm: bool = False

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.false_alarm and self.root_cause is None:
            raise ValueError("a diagnosis that is not a false alarm needs its confirmed root cause")


class DiagnosisAck(Envelope, kw_only=True):
    SCHEMA: ClassVar[str] = "aura.diagnosis_ack/1"
    session: Name
    case_id: str | None = None
    stored: bool
    error: str | None = None


# --- aura.control/1 ----------------------------------------------------------------------------------


class Control(Envelope, kw_only=True):
    SCHEMA: ClassVar[str] = "aura.control/1"
    command: Literal["nominal", "false_alarm"]
    nominal: bool | None = None
    anomaly_id: str | None = None
    by: str = "operator"

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.command == "nominal" and self.nominal is None:
            raise ValueError("a nominal command says on (true) or off (false)")
        if self.command == "false_alarm" and not self.anomaly_id:
            raise ValueError("a false_alarm command names the anomaly id")


# --- aura.search/1 -----------------------------------------------------------------------------------


class SearchQuery(Envelope, kw_only=True):
    SCHEMA: ClassVar[str] = "aura.search/1"
    kind: Literal["query"] = "query"
    anomaly: Anomaly | None = None
    text: str | None = None
    k: Annotated[int, msgspec.Meta(ge=1, le=100)] = 3
    filters: dict[str, str] = {}

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.anomaly is None and not self.text:
            raise ValueError("a search query needs an anomaly or a text")


class SearchHit(msgspec.Struct, kw_only=True):
    id: str
    score: float
    payload: dict[str, Any] = {}


class SearchResult(Envelope, kw_only=True):
    SCHEMA: ClassVar[str] = "aura.search/1"
    kind: Literal["result"] = "result"
    hits: list[SearchHit] = []
    error: str | None = None
    elapsed_ms: NonNegative = 0.0
    models: list[LabelModel] = []  # cases searches: what all the confirmed cases taught of each cause


# --- the codec ---------------------------------------------------------------------------------------

PAYLOADS: tuple[type[Envelope], ...] = (
    Telemetry, Anomaly, Characterisation, DialogTurn, Diagnosis, DiagnosisAck, Control, SearchQuery,
    SearchResult,
)

E = TypeVar("E", bound=Envelope)


class _Head(msgspec.Struct):
    schema: str


_encoder = msgspec.msgpack.Encoder()
_head_decoder = msgspec.msgpack.Decoder(_Head)
_decoders: dict[type[Envelope], msgspec.msgpack.Decoder[Any]] = {}


def encode(payload: Envelope) -> bytes:
    return _encoder.encode(payload)


# What a compressed payload may inflate to: well above any AURA payload, far below what would hurt a service.
MAX_INFLATED = 2 * 1024 * 1024


def inflated(data: bytes) -> bytes:
    """A payload as msgpack: zlib-compressed on the wire above a few kB (aura.common.delivery), or as it came.

    An AURA payload is a msgpack map, which never starts with zlib's first byte (0x78).
    """
    if not data or data[0] != 0x78:
        return data
    inflater = zlib.decompressobj()
    try:
        out = inflater.decompress(data, MAX_INFLATED)
    except zlib.error as exc:
        raise PayloadError(f"not an AURA payload (neither msgpack nor zlib-compressed msgpack): {exc}") from None
    if inflater.unconsumed_tail:
        raise PayloadError(f"a compressed payload inflates past {MAX_INFLATED} bytes: refused")
    return out


def schema_of(data: bytes) -> str:
    """The ``schema`` field of a payload, or PayloadError if it has none."""
    data = inflated(data)
    try:
        return _head_decoder.decode(data).schema
    except (msgspec.DecodeError, msgspec.ValidationError, RecursionError) as exc:  # nested past any payload
        raise PayloadError(f"not an AURA payload (a msgpack map with a 'schema' field): {exc}") from None


def decode(data: bytes, payload_type: type[E]) -> E:
    """Read ``data`` as ``payload_type``, or raise PayloadError saying exactly what is wrong."""
    data = inflated(data)
    found = schema_of(data)
    name, _, major = found.rpartition("/")
    want_name, _, want_major = payload_type.SCHEMA.rpartition("/")
    if name != want_name:
        raise PayloadError(f"expected a {payload_type.SCHEMA} payload, got {found!r}")
    if major != want_major:
        raise PayloadError(
            f"unsupported major version {found!r}: this reader speaks {payload_type.SCHEMA}"
        )
    decoder = _decoders.get(payload_type)
    if decoder is None:
        decoder = _decoders[payload_type] = msgspec.msgpack.Decoder(payload_type)
    try:
        return decoder.decode(data)  # type: ignore[no-any-return]
    except (msgspec.DecodeError, msgspec.ValidationError, RecursionError) as exc:
        raise PayloadError(f"invalid {payload_type.SCHEMA} payload: {exc}") from None


def checked(payload: E) -> E:
    """``payload`` as a reader will take it, or the PayloadError it would give: for a sender to hear it first
    (a Struct built in code is not held to its size and pattern constraints until it is decoded)."""
    return decode(encode(payload), type(payload))


def to_builtins(payload: msgspec.Struct) -> Any:
    """Plain dicts and lists (for JSON files, prompts and archives)."""
    return msgspec.to_builtins(payload)


def from_builtins(obj: Any, payload_type: type[E]) -> E:
    try:
        return msgspec.convert(obj, payload_type)
    except msgspec.ValidationError as exc:
        raise PayloadError(f"invalid {payload_type.SCHEMA} record: {exc}") from None
