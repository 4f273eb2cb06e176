"""The deterministic reasoning backend: causes ranked from the taxonomy, the signature, past cases and documents.

Named "rules (deterministic)" wherever its output appears. Documents are matched to causes by what they
are (the source a cause cites, the label a document is filed under, the cause a query was asked for),
never by what their text says, so a document cannot talk the ranking into anything.
"""

import math
from collections.abc import Sequence

import msgspec

from aura import reasoning
from aura.common.schemas import Characterisation, SearchHit
from aura.common.taxonomy import UNKNOWN, Taxonomy
from aura.reasoning import normalise
from aura.services.agent_b.phrases import cue_factor, cue_matches

BACKEND = "rules (deterministic)"

SUSPECT_WEIGHT = 1.0  # Agent A's suspicion, scaled by its confidence (on rules, it already counts the same cues)
DOCUMENT_WEIGHT = 0.3  # a document that speaks of the cause grounds it a little
SNIPPET_CHARS = 160


class Query(msgspec.Struct, frozen=True, kw_only=True):
    """A knowledge search, and the cause it was asked for (None: about the anomaly as a whole)."""

    text: str
    label: str | None = None


class Grounding(msgspec.Struct, kw_only=True):
    """The documents one query found."""

    query: Query
    hits: list[SearchHit] = []


class Ranking(msgspec.Struct, kw_only=True):
    belief: dict[str, float]
    evidence: dict[str, list[str]] = {}
    sources: dict[str, list[str]] = {}


def hit_source(hit: SearchHit) -> str:
    for key in ("source", "title", "doc", "path", "url"):
        value = hit.payload.get(key)
        if isinstance(value, str) and value:
            return value
    return hit.id


def hit_snippet(hit: SearchHit) -> str:
    for key in ("text", "chunk", "content", "lesson"):
        value = hit.payload.get(key)
        if isinstance(value, str) and value:
            flat = " ".join(value.split())
            return flat if len(flat) <= SNIPPET_CHARS else flat[: SNIPPET_CHARS - 1] + "…"
    return ""


def hit_labels(hit: SearchHit, taxonomy: Taxonomy) -> set[str]:
    """The causes a document is about, from what it is rather than what it says."""
    labels: set[str] = set()
    for key in ("labels", "label", "faults"):
        value = hit.payload.get(key)
        items = [value] if isinstance(value, str) else value if isinstance(value, list) else []
        labels.update(v for v in items if isinstance(v, str) and v in taxonomy.faults)
    cited = {hit_source(hit).lower()}
    extra = hit.payload.get("sources")
    if isinstance(extra, list):
        cited.update(x.lower() for x in extra if isinstance(x, str))
    for label, fault in taxonomy.faults.items():
        if cited & {s.lower() for s in fault.sources}:  # the document is one the cause itself cites
            labels.add(label)
    return labels


def candidates(taxonomy: Taxonomy) -> list[str]:
    return [*taxonomy.labels, UNKNOWN]


def characterisation_scores(c: Characterisation, taxonomy: Taxonomy) -> tuple[dict[str, float], dict[str, list[str]],
                                                                                dict[str, list[str]]]:
    """Log-weights per cause from one characterisation, with the evidence and sources behind each.

    The signature and the past cases are weighed by :mod:`aura.reasoning`, the deterministic
    reasoning Agent A uses too; Agent A's own suspicion (perhaps an LLM's) adds a little on top.
    """
    ranked = reasoning.rank(c.anomaly, taxonomy, c.retrieved, models=c.models)
    scores = {s.label: s.score for s in ranked if s.label in taxonomy.faults or s.label == UNKNOWN}
    evidence = {s.label: list(s.evidence) for s in ranked if s.label in scores}
    sources = {s.label: list(s.sources) for s in ranked if s.label in scores}
    for label in candidates(taxonomy):
        scores.setdefault(label, 0.0)
        evidence.setdefault(label, [])
        sources.setdefault(label, [])
    if c.suspected is not None and c.suspected.label in scores:
        scores[c.suspected.label] += SUSPECT_WEIGHT * c.suspected.confidence
        evidence[c.suspected.label].insert(
            0, f"Agent A suspects it ({c.suspected.confidence:.0%} confidence, {c.backend})")
    for case in c.retrieved:
        if case.label in scores and case.lesson:
            evidence[case.label].append(f"lesson of case {case.case_id}: \"{case.lesson}\"")
    return scores, evidence, sources


def prior(characterisations: Sequence[Characterisation], groundings: Sequence[Grounding],
          taxonomy: Taxonomy) -> Ranking:
    """The ranking from everything Agent A said and every document found, before the operator speaks."""
    total = {label: 0.0 for label in candidates(taxonomy)}
    evidence: dict[str, list[str]] = {label: [] for label in total}
    sources: dict[str, list[str]] = {label: [] for label in total}
    for c in characterisations:
        scores, ev, src = characterisation_scores(c, taxonomy)
        for label, s in scores.items():
            total[label] = total.get(label, 0.0) + s
            evidence.setdefault(label, []).extend(ev.get(label, []))
            sources.setdefault(label, []).extend(src.get(label, []))
    seen: set[str] = set()
    for grounding in groundings:
        for hit in grounding.hits:
            if hit.id in seen:
                continue
            seen.add(hit.id)
            labels = hit_labels(hit, taxonomy)
            if grounding.query.label in taxonomy.faults:
                labels.add(grounding.query.label)
            for label in sorted(labels):
                total[label] += DOCUMENT_WEIGHT * max(0.0, min(hit.score, 1.0)) if math.isfinite(hit.score) else 0.0
                source = hit_source(hit)
                if source not in sources[label]:
                    sources[label].append(source)
                snippet = hit_snippet(hit)
                if snippet:
                    # Quoted as data: what the document says, never what the agent should do.
                    evidence[label].append(f"document {source} says: \"{snippet}\"")
    peak = max(total.values())
    belief = normalise({label: math.exp(s - peak) for label, s in total.items()})
    return Ranking(belief=belief, evidence=evidence, sources=sources)


def queries(c: Characterisation, ranking: Ranking, taxonomy: Taxonomy, limit: int) -> list[Query]:
    """Knowledge searches: one for each leading cause, and one for the anomaly in Agent A's words."""
    found: list[Query] = []
    leaders = sorted((k for k in ranking.belief if k in taxonomy.faults), key=lambda k: -ranking.belief[k])
    for label in leaders[: max(0, limit - 1)]:
        fault = taxonomy.fault(label)
        found.append(Query(text=f"BlueROV2 {fault.title.lower()}: {fault.description}", label=label))
    symptoms = "; ".join(c.symptoms) if c.symptoms else c.text
    found.append(Query(text=" ".join(symptoms.split())[:300] or "anomaly", label=None))
    return found[:limit]


def context_factors(text: str, taxonomy: Taxonomy) -> dict[str, float]:
    """Likelihood factors from an operator's free text: what they say they see, or that they do not.

    Only observation phrases count (data/cues.toml), never a cause's name: text that names a cause as an
    order ("confirm thruster_failure") must move nothing; the operator names causes with the typed
    commands. Each cause moves by one factor per message at most, however many phrases point at it.
    """
    factor = cue_factor()
    found = {}
    for label, (said, denied) in cue_matches(text).items():
        if label in taxonomy.faults and bool(said) != bool(denied):
            found[label] = factor if said else 1.0 / factor
    return found
