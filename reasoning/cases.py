"""Past cases: how alike two anomalies are, a memory hit as a retrieved case, and how much a case weighs."""

import contextlib
import math
from collections.abc import Collection, Iterable, Mapping

import msgspec

from aura.common.channels import HORIZONTAL_SERVOS, VERTICAL_SERVOS
from aura.common.schemas import Anomaly, RetrievedCase, SearchHit
from aura.common.taxonomy import UNKNOWN
from aura.common.vehicle.frames import to_body
from aura.reasoning.clues import SIMILARITY_CUES, WINDOW_CUES, cues
from aura.reasoning.signature import cosine, shares, si


class Weights(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """How the evidence is weighed; an agent's settings may carry their own."""

    unknown_score: float = 0.6  # the score of a cause nobody catalogued: leads when no pattern fits
    # A past case's log-weight at full similarity, and the similarities at which it starts to rise and is full: on
    # the calibration spread, cases of another cause are often 0.8-0.9 alike (`aura calibrate-cases` suggests these).
    case_weight: float = 5.0
    case_ramp: tuple[float, float] = (0.85, 0.9)
    min_case_score: float = 0.6  # similarity below which a retrieved case is not relevant
    # Where a case carries the calibrated probability that it shares the anomaly's cause (reasoning.alike), its
    # weight is at most what that gives, rising from the first to the second (below the first it names nothing).
    alike_ramp: tuple[float, float] = (0.4, 0.8)
    noise: float = 0.1  # an operator's chance of missing what a check shows (see `likelihood`)


DEFAULT_WEIGHTS = Weights()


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
        north, east = (si(entries[n]) if n in entries else 0.0 for n in ("vn", "ve"))
        surge, sway = to_body(north, east, yaw)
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
    return blend(*components(a, b))


def blend(where: float, shown: float) -> float:
    return 0.5 * where + 0.5 * shown


def components(a: Anomaly, b: Anomaly, kept: Mapping[str, float] | None = None) -> tuple[float, float]:
    """The two halves of :func:`similarity`: the cosine of where MD² sits, and that of the cues. ``kept``: the
    window cues a stored case ``b`` kept (reasoning.stored_cues), compared where ``b`` has lost its window."""
    sa, sb = compared_shares(a), compared_shares(b)
    names = sorted(set(sa) | set(sb))
    ca, cb = cues(a), cues(b)
    windowed = bool(b.window_real)
    if kept is not None and not windowed:
        cb, windowed = {**cb, **kept}, True
    # a stored case has lost its window: compare only the cues both can show
    keys = SIMILARITY_CUES if a.window_real and windowed else tuple(
        k for k in SIMILARITY_CUES if k not in WINDOW_CUES)
    return (cosine([math.sqrt(sa.get(n, 0.0)) for n in names], [math.sqrt(sb.get(n, 0.0)) for n in names]),
            cosine([ca[k] for k in keys], [cb[k] for k in keys]))


def case_from_hit(hit: SearchHit, anomaly: Anomaly | None = None,
                  agreeing: Collection[str] = ()) -> RetrievedCase | None:
    """A memory hit as a retrieved case, or None when it carries no usable label.

    Memory's hit payload is the stored case: its confirmed label (``label``, or ``root_cause.label``),
    its lesson (``lesson`` or ``corrected_characterisation``) and its anomaly. Given the anomaly at hand
    and a case that carries its own, the score is their :func:`similarity`; otherwise memory's score. ``agreeing``:
    the taught causes whose cases agree (aura.reasoning.label_models.agreeing), as the calibration trusts them.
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
    alike: float | None = None
    stored = payload.get("anomaly")
    if anomaly is not None and isinstance(stored, Mapping) and isinstance(label, str):
        from aura.reasoning.alike import probability
        from aura.reasoning.stored_cues import stored_window

        with contextlib.suppress(msgspec.ValidationError):  # another shape: memory's own score stands
            # compared on the window cues it kept: on the development seasons its neighbours this alike share its
            # cause more often (EVALUATION.md, "A stored case keeps its window's cues")
            where, shown = components(anomaly, msgspec.convert(stored, Anomaly), stored_window(payload)[0])
            score, alike = blend(where, shown), probability(where, shown, label, agrees=label in agreeing)
    led = payload.get("led")
    overturned = led.get("label") if isinstance(led, Mapping) else None
    overturned = overturned if isinstance(overturned, str) and overturned not in (label, UNKNOWN) else None
    try:
        return msgspec.convert({"case_id": str(case_id or hit.id), "label": label, "lesson": str(lesson or ""),
                                "score": score, "overturned": overturned, "alike": alike}, RetrievedCase)
    except (msgspec.ValidationError, TypeError, ValueError):
        return None


def relevant(cases: Iterable[RetrievedCase], weights: Weights = DEFAULT_WEIGHTS) -> list[RetrievedCase]:
    return sorted((c for c in cases if math.isfinite(c.score) and c.score >= weights.min_case_score),
                  key=lambda c: -c.score)
