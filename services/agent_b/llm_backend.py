"""Agent B on an LLM: structured steps through :class:`aura.common.llm.StructuredChat`, rules as the fallback.

Gemma 3 has no native tool calling in Ollama, so the one tool (knowledge search) is driven by a
structured step: the model returns a JSON list of queries, validated, and the dialog runs them. Every
answer is validated against the taxonomy; anything the LLM cannot deliver (unreachable, too slow,
invalid twice) is answered by the rules backend, labelled with the reason. Untrusted text (the
characterisation, documents, the operator's words) goes into the user message only, as JSON string
values, under a system prompt that says it is data.
"""

import json
import logging
import time
from collections.abc import Callable, Mapping, Sequence
from functools import cache
from importlib.resources import files
from typing import Annotated, Any, Protocol, TypeVar

import msgspec

from aura.common.llm import LLMUnavailable, backend_label
from aura.common.logs import Throttled
from aura.common.schemas import Characterisation
from aura.common.taxonomy import UNKNOWN, Taxonomy
from aura.reasoning import normalise
from aura.services.agent_b import rules
from aura.services.agent_b.backend import CHALLENGE_FACTOR, Interpretation, TextKind, rules_reading
from aura.services.agent_b.rules import Grounding, Query, Ranking

log = logging.getLogger("aura.agent_b.llm")

LLM_SHARE = 0.75  # the LLM's ranking, blended with the rules' so no cause the data supports vanishes
QueryText = Annotated[str, msgspec.Meta(min_length=3, max_length=300)]
Factor = Annotated[float, msgspec.Meta(ge=0.2, le=5.0)]
Unit = Annotated[float, msgspec.Meta(ge=0.0, le=1.0)]
A = TypeVar("A", bound=msgspec.Struct)


class QueriesAnswer(msgspec.Struct, forbid_unknown_fields=False):
    queries: Annotated[list[QueryText], msgspec.Meta(min_length=1, max_length=8)]


class RankedCause(msgspec.Struct):
    label: str
    probability: Unit
    evidence: list[Annotated[str, msgspec.Meta(max_length=400)]] = []
    sources: list[str] = []


class RankAnswer(msgspec.Struct):
    hypotheses: Annotated[list[RankedCause], msgspec.Meta(min_length=1, max_length=12)]


class CauseFactor(msgspec.Struct):
    label: str
    factor: Factor
    reason: str = ""


class InterpretAnswer(msgspec.Struct):
    factors: list[CauseFactor] = []
    note: Annotated[str, msgspec.Meta(max_length=400)] = ""


class Chat(Protocol):
    """What this backend needs of :class:`aura.common.llm.StructuredChat`."""

    label: str

    def ask(self, system: str, user: str, answer_type: type[A], validate: Any = None) -> A: ...


@cache
def prompt(name: str) -> str:
    return (files("aura.services.agent_b") / "prompts" / f"{name}.md").read_text(encoding="utf-8")


def _labels_problem(labels: Sequence[str], taxonomy: Taxonomy) -> str | None:
    unknown = [x for x in labels if x not in taxonomy.faults and x != UNKNOWN]
    if unknown:
        return f"labels not in the taxonomy: {', '.join(unknown)}; use one of {', '.join(taxonomy.labels)} or unknown"
    return None


def taxonomy_view(taxonomy: Taxonomy) -> list[dict[str, Any]]:
    return [{"label": f.label, "title": f.title, "description": f.description, "pattern": f.pattern,
             **({"telling_findings": taught_findings(f.label, taxonomy)} if f.learned else {})}
            for f in taxonomy.faults.values()]


def taught_findings(label: str, taxonomy: Taxonomy) -> dict[str, str]:
    """What tells a cause an operator taught: per check, the finding (not the normal answer) its cases showed."""
    return {c.id: c.expect[label] for c in taxonomy.checks.values() if label in c.expect}


def characterisation_view(c: Characterisation) -> dict[str, Any]:
    return {
        "anomaly_id": c.anomaly.id, "mode": c.anomaly.mode, "md2": round(c.anomaly.md2, 3),
        "threshold": round(c.anomaly.threshold, 3), "test": c.anomaly.test,
        "held": msgspec.to_builtins(c.anomaly.held),
        # the vehicle's sensors against each other: two water-pressure sensors parting, the compass's field stepping
        "depths": msgspec.to_builtins(c.anomaly.depths), "field": msgspec.to_builtins(c.anomaly.field),
        "signature": [{"channel": e.channel, "mavlink": f"{e.mavlink_msg}.{e.field}", "unit": e.unit,
                       "expected": e.expected, "observed": e.observed, "deviation": e.deviation,
                       "share_of_md2": round(c.anomaly.contributions.get(e.channel, 0.0), 4)}
                      for e in c.anomaly.signature],
        "characterisation": c.text, "symptoms": c.symptoms,
        "suspected": None if c.suspected is None else {"label": c.suspected.label,
                                                       "confidence": c.suspected.confidence},
        "past_cases": [{"case_id": r.case_id, "label": r.label, "score": r.score, "lesson": r.lesson,
                        "overturned": r.overturned, "same_cause_probability": r.alike} for r in c.retrieved],
        "learned_from_cases": [{"label": m.label, "cases": m.cases, "outside_taxonomy": m.learned,
                                "findings": m.findings} for m in c.models],
        "agent_a_backend": c.backend,
    }


def data(obj: Any) -> str:
    """The user message: one JSON object, so every untrusted text is a quoted string value."""
    return json.dumps(obj, ensure_ascii=False, indent=1)


class LLMReasoner:
    """Agent B's reasoner on an LLM, falling back to the rules backend step by step."""

    def __init__(self, chat: Chat, cooldown: float = 30.0, clock: Callable[[], float] = time.monotonic) -> None:
        self.chat = chat
        self.cooldown = cooldown
        self.clock = clock
        self.fallbacks = 0
        self._down_until = 0.0
        self._down_reason = ""
        self._warn = Throttled(log)

    def _ask(self, system: str, user: str, answer_type: type[A], validate: Any = None) -> A:
        """The chat's answer; while a server that timed out or was unreachable cools down, none at once.

        One turn may take several LLM steps; without this, a dead server would cost each step its deadline.
        """
        if self.clock() < self._down_until:
            raise LLMUnavailable(self._down_reason)
        try:
            return self.chat.ask(system, user, answer_type, validate)
        except LLMUnavailable as exc:
            if not exc.reason.startswith("invalid output"):  # the server is up when it answers badly
                self._down_until = self.clock() + self.cooldown
                self._down_reason = exc.reason
            raise

    def _fallback(self, step: str, exc: LLMUnavailable) -> str:
        self.fallbacks += 1
        self._warn.warning(f"fallback:{step}", "%s unavailable for %s (%s); the rules backend answers",
                           self.chat.label, step, exc.reason)
        return backend_label(exc.reason)

    def formulate(self, c: Characterisation, ranking: Ranking, taxonomy: Taxonomy,
                  limit: int) -> tuple[list[Query], str]:
        user = data({"anomaly": characterisation_view(c), "taxonomy": taxonomy_view(taxonomy),
                     "max_queries": limit})
        system = prompt("queries").replace("{max_queries}", str(limit))
        try:
            answer = self._ask(system, user, QueriesAnswer)
        except LLMUnavailable as exc:
            return rules.queries(c, ranking, taxonomy, limit), self._fallback("queries", exc)
        unique = list(dict.fromkeys(" ".join(q.split()) for q in answer.queries))[:limit]
        return [Query(text=q) for q in unique], self.chat.label

    def rank(self, characterisations: Sequence[Characterisation], groundings: Sequence[Grounding],
             taxonomy: Taxonomy) -> tuple[Ranking, str]:
        base = rules.prior(characterisations, groundings, taxonomy)
        documents = [{"id": h.id, "source": rules.hit_source(h), "score": round(h.score, 4),
                      "text": rules.hit_snippet(h), "query": g.query.text}
                     for g in groundings for h in g.hits]
        known_sources = {d["source"] for d in documents} | {
            r.case_id for c in characterisations for r in c.retrieved}
        user = data({"anomaly": [characterisation_view(c) for c in characterisations], "documents": documents,
                     "taxonomy": taxonomy_view(taxonomy),
                     "deterministic_ranking": {k: round(v, 4) for k, v in base.belief.items()}})

        def validate(answer: RankAnswer) -> str | None:
            return _labels_problem([h.label for h in answer.hypotheses], taxonomy)

        try:
            answer = self._ask(prompt("rank"), user, RankAnswer, validate)
        except LLMUnavailable as exc:
            return base, self._fallback("ranking", exc)
        llm = normalise({h.label: h.probability for h in answer.hypotheses})
        belief = normalise({k: LLM_SHARE * llm.get(k, 0.0) + (1.0 - LLM_SHARE) * p for k, p in base.belief.items()})
        evidence = {k: list(v) for k, v in base.evidence.items()}
        sources = {k: list(v) for k, v in base.sources.items()}
        for h in answer.hypotheses:
            evidence[h.label] = [*h.evidence, *evidence.get(h.label, [])]
            cited = [s for s in h.sources if s in known_sources and s not in sources.get(h.label, [])]
            sources[h.label] = [*sources.get(h.label, []), *cited]  # only what was really retrieved
        return Ranking(belief=belief, evidence=evidence, sources=sources), self.chat.label

    def interpret(self, text: str, kind: TextKind, belief: Mapping[str, float], taxonomy: Taxonomy) -> Interpretation:
        user = data({"kind": kind, "operator_text": text, "taxonomy": taxonomy_view(taxonomy),
                     "current_belief": {k: round(v, 4) for k, v in belief.items()}})

        def validate(answer: InterpretAnswer) -> str | None:
            return _labels_problem([f.label for f in answer.factors], taxonomy)

        try:
            answer = self._ask(prompt("interpret"), user, InterpretAnswer, validate)
        except LLMUnavailable as exc:
            return rules_reading(text, kind, belief, taxonomy, backend=self._fallback("reading", exc))
        factors = {f.label: f.factor for f in answer.factors}
        if kind == "challenge" and belief:
            leader = max(belief, key=lambda k: belief[k])
            factors.setdefault(leader, CHALLENGE_FACTOR)  # a challenge is doubt, unless the model argues back
        note = answer.note or "; ".join(f"{f.label}: x{f.factor:g} ({f.reason})" for f in answer.factors)
        return Interpretation(factors, note or "nothing that bears on a cause", self.chat.label)
