"""Agent A: an anomaly and the past cases memory retrieved become a problem characterisation.

Pure: an ``aura.anomaly/1`` payload and retrieved cases in, an ``aura.characterisation/1`` payload out.
With a chat (the ollama backend) the LLM writes it from the structured JSON of the deviation and the
retrieved lessons; without one, or when the LLM is unreachable, late or invalid twice, the deterministic
rules write it and say so in ``backend``.
"""

import json
import logging
import time
from collections.abc import Callable, Sequence
from functools import cache
from importlib.resources import files
from typing import Annotated, Protocol, TypeVar

import msgspec

from aura import reasoning
from aura.common.llm import LLMUnavailable, backend_label
from aura.common.logs import Throttled
from aura.common.schemas import Anomaly, Characterisation, LabelModel, RetrievedCase, SuspectedCause
from aura.common.taxonomy import UNKNOWN, Taxonomy, load_taxonomy
from aura.reasoning import label_models
from aura.services.agent_a.config import AgentASettings

log = logging.getLogger("aura.agent_a")

T = TypeVar("T", bound=msgspec.Struct)


class Chat(Protocol):
    """What Agent A needs of an LLM: aura.common.llm.StructuredChat, or a stand-in in tests."""

    label: str
    model: str

    def ask(self, system: str, user: str, answer_type: type[T],
            validate: Callable[[T], str | None] | None = None) -> T: ...


class AgentAAnswer(msgspec.Struct, kw_only=True):
    """What the LLM must answer (its JSON schema is the chat's ``format``)."""

    text: Annotated[str, msgspec.Meta(min_length=1, max_length=2000)]
    symptoms: Annotated[list[Annotated[str, msgspec.Meta(max_length=300)]], msgspec.Meta(max_length=12)] = []
    suspected_label: str | None = None
    confidence: Annotated[float, msgspec.Meta(ge=0.0, le=1.0)] = 0.0
    check: str | None = None
    cited_cases: list[str] = []


@cache
def prompt(name: str) -> str:
    return (files("aura.services.agent_a") / "prompts" / name).read_text(encoding="utf-8")


# --- the deterministic backend -----------------------------------------------------------------------

_SUBJECT = {"heading": "the compass heading", "yaw": "the compass heading", "depth": "the depth reading",
            "climb": "the vertical motion", "vd": "the vertical motion", "groundspeed": "the vehicle's speed",
            "vn": "the horizontal motion", "ve": "the horizontal motion", "roll": "the vehicle's attitude",
            "pitch": "the vehicle's attitude", "yaw_rate": "the turn rate"}


def _subject(anomaly: Anomaly) -> str:
    entries = reasoning.ordered_signature(anomaly)
    if not entries:
        return "the vehicle's telemetry"
    name = entries[0].channel
    return "the thruster outputs" if name.startswith("servo") else _SUBJECT.get(name, f"{name.replace('_', ' ')}")


def _transcript(anomaly: Anomaly, facts: list[str]) -> str:
    if not facts:
        return (f"The vehicle's telemetry departed from the digital twin's (MD² {anomaly.md2:.1f} over threshold "
                f"{anomaly.threshold:.1f}), with no single channel deviating beyond its usual range.")
    mode = f" in {anomaly.mode}" if anomaly.mode else ""
    return " ".join(facts) + f" (MD² {anomaly.md2:.1f} over threshold {anomaly.threshold:.1f}{mode}.)"


def _title(label: str, taxonomy: Taxonomy) -> str:
    fault = taxonomy.faults.get(label)
    return fault.title.lower() if fault else label.replace("_", " ")


class Assessment(msgspec.Struct, frozen=True, kw_only=True):
    """What the deterministic reasoning makes of an anomaly and its cases, shared by both backends."""

    relevant: list[RetrievedCase]
    ranked: list[reasoning.Scored]
    candidates: list[reasoning.Scored]  # the causes that fit well enough to be named at all
    leader: reasoning.Scored | None  # the cause to name: a relevant case's, or a pattern clearly ahead


def read(anomaly: Anomaly, cases: Sequence[RetrievedCase], settings: AgentASettings, taxonomy: Taxonomy,
         models: Sequence[LabelModel] = ()) -> Assessment:
    weights = reasoning.Weights(min_case_score=settings.min_case_score)
    relevant = reasoning.relevant(cases, weights)
    # a cause the operator taught, with a model of its own, may be named from its pattern as a catalogued one is
    taxonomy = label_models.with_learned(taxonomy, models)
    ranked = reasoning.rank(anomaly, taxonomy, relevant, weights=weights, models=models)
    case_labels = {c.label for c in relevant} - {"false_alarm", UNKNOWN}
    top = ranked[0].probability if ranked else 0.0
    candidates = [s for s in ranked if s.probability >= settings.candidate_share * top
                  and (s.label in case_labels or (settings.name_cause_from_patterns and s.label in taxonomy.faults))]
    candidates = candidates[: settings.max_candidates]
    # a case names its cause only where the calibration holds it likely enough to be this anomaly's (reasoning.alike)
    naming = {c.label for c in relevant if c.alike is None or c.alike >= weights.alike_ramp[0]}
    leader = ranked[0] if ranked and ranked[0].label in case_labels & naming else None
    false_alarm = any(c.label == "false_alarm" for c in relevant)  # an operator's judgement beats a pattern
    if (leader is None and settings.name_cause_from_patterns and not false_alarm and ranked
            and ranked[0].label in taxonomy.faults):
        runner_up = ranked[1].probability if len(ranked) > 1 else 0.0
        if ranked[0].probability >= max(settings.pattern_min_probability, settings.pattern_lead * runner_up):
            leader = ranked[0]
    return Assessment(relevant=relevant, ranked=ranked, candidates=candidates, leader=leader)


def rules_characterisation(
    anomaly: Anomaly,
    cases: Sequence[RetrievedCase],
    settings: AgentASettings,
    taxonomy: Taxonomy,
    models: Sequence[LabelModel] = (),
) -> tuple[str, list[str], SuspectedCause | None, str | None]:
    """Text, symptoms, suspected cause and check from the anomaly, the cases' labels and scores and the learned
    models only."""
    facts = reasoning.facts(anomaly, settings.max_facts)
    reading = read(anomaly, cases, settings, taxonomy, models)
    text = _transcript(anomaly, facts)
    symptoms = list(facts)
    leader = reading.leader
    alarms = [c.case_id for c in reading.relevant if c.label == "false_alarm"]
    if alarms and leader is None:
        text += (f" A similar anomaly was confirmed as a false alarm before (case {', '.join(alarms[:3])}); "
                 "the operator may judge this one the same way.")
        return text, symptoms, None, None
    if leader is None:
        return text, symptoms, None, None
    ids = [c.case_id for c in reading.relevant if c.label == leader.label][:3]
    fault = taxonomy.faults.get(leader.label)
    if ids:
        text = (f"An anomaly was detected in {_subject(anomaly)}. {text} This pattern is consistent with "
                f"previously validated instances of {_title(leader.label, taxonomy)} "
                f"(case{'s' if len(ids) > 1 else ''} {', '.join(ids)}).")
    else:
        text += (f" The residual pattern resembles {_title(leader.label, taxonomy)} in the fault taxonomy "
                 "(no validated case yet).")
    if fault is not None:
        text += f" {fault.description}"
    if leader.test is not None:
        c = taxonomy.checks[leader.test]
        text += f" Suggested check ({c.id}): {c.ask}"
    return text, symptoms, SuspectedCause(label=leader.label, confidence=round(leader.probability, 3)), leader.test


# --- the LLM backend ---------------------------------------------------------------------------------


def llm_input(anomaly: Anomaly, cases: Sequence[RetrievedCase], settings: AgentASettings,
              taxonomy: Taxonomy, models: Sequence[LabelModel] = ()) -> str:
    """The user message: the structured JSON of the deviation and the retrieved lessons, as quoted data."""
    reading = read(anomaly, cases, settings, taxonomy, models)
    relevant_ids = {c.case_id for c in reading.relevant}
    share = reasoning.shares(anomaly)
    data = {
        "anomaly": {
            "id": anomaly.id, "vehicle": anomaly.vehicle, "mode": anomaly.mode, "frame": anomaly.frame,
            "onset_t": anomaly.onset_t, "detected_t": anomaly.detected_t, "md2": round(anomaly.md2, 3),
            "threshold": round(anomaly.threshold, 3), "p_value": anomaly.p_value, "test": anomaly.test,
            "held": msgspec.to_builtins(anomaly.held), "depths": msgspec.to_builtins(anomaly.depths),
            "field": msgspec.to_builtins(anomaly.field),
            "signature": [{"channel": e.channel, "mavlink_msg": e.mavlink_msg, "field": e.field, "unit": e.unit,
                           "expected": round(e.expected, 3), "observed": round(e.observed, 3),
                           "deviation": round(e.deviation, 3), "share_of_md2": round(share.get(e.channel, 0.0), 3)}
                          for e in anomaly.signature],
        },
        "facts": reasoning.facts(anomaly, settings.max_facts),
        "retrieved_cases": [{"case_id": c.case_id, "label": c.label, "similarity": round(c.score, 3),
                             "same_cause_probability": None if c.alike is None else round(c.alike, 3),
                             "relevant": c.case_id in relevant_ids, "lesson": c.lesson} for c in cases],
        "candidates": [{"label": s.label, "rules_probability": round(s.probability, 3),
                        "evidence": s.evidence[:4], "check": s.test} for s in reading.candidates],
        "learned_from_cases": [{"label": m.label, "cases": m.cases, "outside_taxonomy": m.learned,
                                "cue_weights": dict(sorted(m.weights.items(), key=lambda kv: -abs(kv[1]))[:6])}
                               for m in models],
        "labels": [{"label": f.label, "title": f.title} for f in taxonomy.faults.values()],
        "checks": [{"id": c.id, "title": c.title, "confirms": sorted(c.expect)} for c in taxonomy.checks.values()],
    }
    return prompt("user.md").replace("{data}", json.dumps(data, ensure_ascii=False, separators=(",", ":")))


def validator(anomaly: Anomaly, cases: Sequence[RetrievedCase], settings: AgentASettings,
              taxonomy: Taxonomy, models: Sequence[LabelModel] = ()) -> Callable[[AgentAAnswer], str | None]:
    """What the schema cannot say: labels, checks and case ids must be real, and a named cause must be one
    the deterministic reading holds possible (a relevant case's label, or a pattern candidate), so that no
    text the LLM read can make it name any other."""
    reading = read(anomaly, cases, settings, taxonomy, models)
    case_ids = {c.case_id for c in reading.relevant}
    labels = {*taxonomy.faults, UNKNOWN, *(c.label for c in reading.relevant), *(m.label for m in models)}
    allowed = {s.label for s in reading.candidates}

    def check(answer: AgentAAnswer) -> str | None:
        if not answer.text.strip():
            return "text is empty"
        if answer.suspected_label is not None and answer.suspected_label not in labels:
            return f"suspected_label {answer.suspected_label!r} is not one of {', '.join(sorted(labels))}"
        if answer.check is not None and answer.check not in taxonomy.checks:
            return f"check {answer.check!r} is not a catalogue check id"
        unknown_ids = [c for c in answer.cited_cases if c not in case_ids]
        if unknown_ids:
            return f"cited_cases {unknown_ids} are not relevant retrieved cases"
        if answer.suspected_label in (None, UNKNOWN) or answer.suspected_label in allowed:
            return None
        if not allowed:
            return "neither a relevant case nor the signature supports a cause, so suspected_label must be null"
        return f"suspected_label must be one of the candidates ({', '.join(sorted(allowed))}) or null"

    return check


def _from_llm(answer: AgentAAnswer, anomaly: Anomaly, settings: AgentASettings,
              taxonomy: Taxonomy) -> tuple[str, list[str], SuspectedCause | None, str | None]:
    suspected = None
    check = answer.check
    if answer.suspected_label not in (None, UNKNOWN):
        suspected = msgspec.convert({"label": answer.suspected_label, "confidence": answer.confidence},
                                    SuspectedCause)
        # a named cause always comes with the check that would confirm it
        check = check or reasoning.confirming_check(suspected.label, taxonomy)
    symptoms = [s.strip() for s in answer.symptoms if s.strip()] or reasoning.facts(anomaly, settings.max_facts)
    return answer.text.strip(), symptoms, suspected, check


# --- the agent ---------------------------------------------------------------------------------------


def characterise(
    anomaly: Anomaly,
    cases: Sequence[RetrievedCase],
    chat: Chat | None,
    *,
    settings: AgentASettings | None = None,
    taxonomy: Taxonomy | None = None,
    memory_problem: str | None = None,
    session: str | None = None,
    seq: int = 0,
    skip_llm: str | None = None,
    models: Sequence[LabelModel] = (),
) -> Characterisation:
    """The characterisation of ``anomaly``: by the LLM when ``chat`` is given and answers, else by rules.

    ``memory_problem`` says why there are no cases (memory down or late); ``session`` is the vehicle's
    open dialog that this anomaly joins; ``skip_llm`` is why the rules answer although there is a chat;
    ``models`` what memory's cases taught of each cause (its search reply's).
    """
    start = time.perf_counter()
    settings = settings or AgentASettings()
    taxonomy = taxonomy or load_taxonomy()
    backend = backend_label()
    if chat is not None and skip_llm:
        chat, backend = None, backend_label(skip_llm)
    model: str | None = None
    result = None
    if chat is not None:
        try:
            answer = chat.ask(prompt("system.md"), llm_input(anomaly, cases, settings, taxonomy, models),
                              AgentAAnswer, validator(anomaly, cases, settings, taxonomy, models))
            result = _from_llm(answer, anomaly, settings, taxonomy)
            backend, model = chat.label, chat.model
        except LLMUnavailable as exc:
            log.warning("%s unavailable for anomaly %s (%s); the deterministic rules answer", chat.label,
                        anomaly.id, exc.reason)
            backend = backend_label(exc.reason)
    if result is None:
        result = rules_characterisation(anomaly, cases, settings, taxonomy, models)
    text, symptoms, suspected, check = result
    if memory_problem:
        text += f" No past cases were consulted: {memory_problem}."
    return Characterisation(
        vehicle=anomaly.vehicle, t=anomaly.t, seq=seq, anomaly=anomaly, text=text, symptoms=symptoms,
        suspected=suspected, check=check, retrieved=list(cases), backend=backend, model=model,
        elapsed_ms=(time.perf_counter() - start) * 1000.0, session=session, models=list(models),
    )


_unscored = Throttled(log, interval=3600.0)


def cases_from_replies(replies: Sequence[bytes], timeout_s: float,
                       anomaly: Anomaly | None = None) -> tuple[list[RetrievedCase], str | None]:
    """Memory's ``aura.search/1`` replies as retrieved cases, and what went wrong if there are none.

    With ``anomaly``, each case's score is its similarity to it (see reasoning.case_from_hit).
    """
    from aura.common.schemas import PayloadError, SearchResult, decode

    if not replies:
        return [], f"memory did not answer within {timeout_s:g} s"
    cases: list[RetrievedCase] = []
    problems: list[str] = []
    for data in replies:
        try:
            result = decode(data, SearchResult)
        except PayloadError as exc:
            problems.append(str(exc))
            continue
        if result.error:
            problems.append(f"memory reported: {result.error}")
        for hit in result.hits:
            case = reasoning.case_from_hit(hit, anomaly, label_models.agreeing(result.models))
            if anomaly is None and isinstance(hit.payload.get("anomaly"), dict):
                _unscored.warning("unscored", "memory's hits are kept with memory's own scores (its fused rank, "
                                  "not a similarity): pass the anomaly to cases_from_replies to judge relevance")
            if case is None:
                log.info("ignored memory hit %s: it carries no usable label", hit.id)
            else:
                cases.append(case)
    best: dict[str, RetrievedCase] = {}
    for case in sorted(cases, key=lambda c: -c.score):
        best.setdefault(case.case_id, case)  # several memories may answer: each case once, its best score
    unique = list(best.values())
    return unique, (None if unique or not problems else "; ".join(problems)[:200])
