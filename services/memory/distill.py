"""Stage 3, distillation: an operator-confirmed aura.diagnosis/1 becomes one case in memory.

The case is the tuple (raw anomaly data -> correct problem characterisation): the anomaly's numbers as
the detector gave them, the confirmed root cause, Agent A's first characterisation and the operator's
corrected one (the lesson). Only confirmed causes are distilled: never a false alarm, never a diagnosis
whose last operator word was a rejection.
"""

import math
import uuid
from dataclasses import dataclass
from typing import Any, Literal

import msgspec

from aura.common.schemas import Anomaly, Diagnosis, HeldVelocity, from_builtins, to_builtins
from aura.common.taxonomy import UNKNOWN
from aura.reasoning.stored_cues import KEY as WINDOW_CUES_KEY
from aura.reasoning.stored_cues import read_window
from aura.services.memory.signature import signature_of

Verdict = Literal["distilled", "false_alarm", "rejected", "unknown_cause"]

# Case ids are stable per (vehicle, session): the same diagnosis delivered twice is one case.
_NAMESPACE = uuid.UUID("4f1c3a52-8d7e-4b6a-9c0e-5a2b7d9e1f30")
_DECISIVE = ("confirm", "reject", "false_alarm")


def case_id(vehicle: str, session: str) -> str:
    return str(uuid.uuid5(_NAMESPACE, f"{vehicle}/{session}"))


@dataclass(frozen=True)
class Case:
    id: str
    payload: dict[str, Any]
    signature: list[float] | None  # the numeric evidence; None if the anomaly names no channel
    document: str  # what the lexical evidence matches
    lesson: str  # what the dense evidence embeds


def verdict(diagnosis: Diagnosis) -> tuple[Verdict, str]:
    """Whether a diagnosis is distilled, and why not when it is not."""
    if diagnosis.false_alarm:
        return "false_alarm", "a false alarm is archived, never distilled"
    decisive = [t for t in diagnosis.transcript if t.who == "operator" and t.kind in _DECISIVE]
    if decisive and decisive[-1].kind != "confirm":
        return "rejected", f"the operator's last word was {decisive[-1].kind!r}, not a confirmation"
    assert diagnosis.root_cause is not None  # the schema guarantees it for a diagnosis that is no false alarm
    if diagnosis.root_cause.label == UNKNOWN:
        return "unknown_cause", "a confirmed 'unknown' cause teaches nothing to retrieve"
    return "distilled", ""


def anomaly_core(anomaly: Anomaly) -> dict[str, Any]:
    """The anomaly without its raw windows and trace, which stay in the session archive.

    What the hold test saw stays: it is a handful of numbers, and the cues read from it (outputs that moved
    or held under unchanged sticks) are much of what tells a weak thruster from a current in a later anomaly.
    Non-finite numbers are left out: they mean nothing to retrieval and JSON (a Qdrant server, an
    export) cannot carry them.
    """
    contributions = _finite_values(anomaly.contributions)
    signature = [e for e in anomaly.signature
                 if all(math.isfinite(x) for x in (e.expected, e.observed, e.deviation))]
    core = anomaly.__class__(
        vehicle=anomaly.vehicle, t=anomaly.t, seq=anomaly.seq, id=anomaly.id, onset_t=anomaly.onset_t,
        detected_t=anomaly.detected_t, md2=anomaly.md2, threshold=anomaly.threshold, dof=anomaly.dof,
        p_value=anomaly.p_value, contributions=contributions, signature=signature,
        mode=anomaly.mode, frame=anomaly.frame, gated=list(anomaly.gated), held=_finite_held(anomaly.held),
    )
    out: dict[str, Any] = to_builtins(core)
    for heavy in ("window_real", "window_twin", "trace"):
        out.pop(heavy, None)
    return out


def _finite_held(held: HeldVelocity | None) -> HeldVelocity | None:
    """The hold test's change, or None when a velocity is not finite; outputs that are not finite are left out."""
    if held is None or not all(math.isfinite(v) for v in (held.surge_before, held.sway_before, held.surge_now,
                                                          held.sway_now)):
        return None
    return msgspec.structs.replace(held, outputs_before=_finite_values(held.outputs_before),
                                   outputs_now=_finite_values(held.outputs_now),
                                   outputs_spread=_finite_values(held.outputs_spread))


def _finite_values(values: dict[str, float]) -> dict[str, float]:
    return {k: v for k, v in values.items() if math.isfinite(v)}


def lesson_of(diagnosis: Diagnosis) -> str:
    """The corrected characterisation; without one, the confirmed cause in the operator's words."""
    if diagnosis.corrected_characterisation.strip():
        return diagnosis.corrected_characterisation.strip()
    assert diagnosis.root_cause is not None
    parts = [diagnosis.root_cause.text.strip()]
    if diagnosis.root_cause.description:
        parts.append(diagnosis.root_cause.description.strip())
    return " ".join(p for p in parts if p)


def distil(diagnosis: Diagnosis) -> Case | None:
    """The case an operator-confirmed diagnosis teaches, or None when it is not to be distilled."""
    status, _ = verdict(diagnosis)
    if status != "distilled":
        return None
    cause = diagnosis.root_cause
    assert cause is not None
    anomaly = diagnosis.anomaly
    first = diagnosis.first_characterisation
    payload: dict[str, Any] = {
        "case_id": case_id(diagnosis.vehicle, diagnosis.session),
        "session": diagnosis.session,
        "vehicle": diagnosis.vehicle,
        "frame": anomaly.frame,
        "mode": anomaly.mode,
        "t": diagnosis.t,
        "label": cause.label,
        "label_description": cause.description,
        "new_label": cause.new,
        "root_cause": cause.text,
        "confirmed_by": diagnosis.confirmed_by,
        "turns": diagnosis.turns,
        "anomaly_id": anomaly.id,
        "anomaly": anomaly_core(anomaly),
        WINDOW_CUES_KEY: read_window(anomaly),  # read here: the stored anomaly loses its windows
        "first_characterisation": None if first is None else to_builtins(first),
        "corrected_characterisation": diagnosis.corrected_characterisation,
        "lesson": lesson_of(diagnosis),
        "led": led_with(diagnosis),
        "answers": {t.answer.check: t.answer.value for t in diagnosis.transcript
                    if t.who == "operator" and t.answer is not None},
    }
    return case_from_payload(payload)


def led_with(diagnosis: Diagnosis) -> dict[str, Any] | None:
    """The cause the agents first led with ({label, probability}): what a correction overturned, if not the one
    confirmed. Agent B's first ranked turn, else Agent A's suspicion; None when neither named one."""
    for turn in diagnosis.transcript:
        if turn.who == "agent" and turn.hypotheses:
            lead = turn.hypotheses[0]
            return {"label": lead.label, "probability": lead.probability}
    first = diagnosis.first_characterisation
    if first is not None and first.suspected is not None:
        return {"label": first.suspected.label, "probability": first.suspected.confidence}
    return None


def case_from_payload(payload: dict[str, Any]) -> Case:
    """A case's evidence rebuilt from its stored payload (for re-indexing and import): vectors are derived."""
    anomaly = from_builtins(payload["anomaly"], Anomaly)
    signature = signature_of(anomaly)
    payload = {**payload, "signature_text": signature.text}
    label = str(payload["label"])
    document = " ".join(
        str(x) for x in (label.replace("_", " "), payload.get("root_cause") or "",
                         payload.get("label_description") or "", payload["lesson"], signature.text) if x
    )
    return Case(str(payload["case_id"]), payload, signature.vector, document, str(payload["lesson"]))
