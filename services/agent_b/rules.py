"""The deterministic reasoning backend: causes ranked from the taxonomy, the signature, past cases and documents.

Named "rules (deterministic)" wherever its output appears. Documents are matched to causes by what they
are (the source a cause cites, the label a document is filed under, the cause a query was asked for),
never by what their text says, so a document cannot talk the ranking into anything.
"""

import math
import re
from collections.abc import Sequence

import msgspec

from aura.common.schemas import Anomaly, Characterisation, SearchHit
from aura.common.taxonomy import UNKNOWN, Taxonomy
from aura.services.agent_b.ranking import cue_factor, cue_matches, normalise

BACKEND = "rules (deterministic)"

UNKNOWN_WEIGHT = 0.4  # the taxonomy rarely misses a cause entirely, but it can
SUSPECT_WEIGHT = 2.5  # Agent A's suspicion, scaled by its confidence
CASE_WEIGHT = 2.0  # an operator-confirmed past case, scaled by its similarity
SIGNATURE_WEIGHT = 2.0  # the share of MD² on a cause's typical channels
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


def servo_group(channel: str, frame: str | None) -> str | None:
    """'servo_horizontal' or 'servo_vertical' for a thruster output channel, as faults.toml names them."""
    match = re.fullmatch(r"servo(\d)", channel)
    if match is None:
        return None
    n = int(match.group(1))
    vertical = range(5, 9) if frame == "vectored_6dof" else range(5, 7)
    return "servo_vertical" if n in vertical else "servo_horizontal"


def channel_shares(anomaly: Anomaly) -> dict[str, float]:
    """Each channel's share of MD², with thruster outputs also counted under their group's name."""
    shares: dict[str, float] = {}
    raw = anomaly.contributions or {e.channel: 1.0 / len(anomaly.signature) for e in anomaly.signature}
    for channel, share in raw.items():
        if not math.isfinite(share) or share <= 0.0:
            continue
        shares[channel] = shares.get(channel, 0.0) + share
        group = servo_group(channel, anomaly.frame)
        if group:
            shares[group] = shares.get(group, 0.0) + share
    return shares


def describe_entry(anomaly: Anomaly, channel: str) -> str | None:
    for entry in anomaly.signature:
        if entry.channel == channel:
            return (f"{entry.mavlink_msg}.{entry.field} observed {entry.observed:.4g} {entry.unit}, "
                    f"expected {entry.expected:.4g} (deviation {entry.deviation:+.4g})")
    return None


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
    source = hit_source(hit).lower()
    for label, fault in taxonomy.faults.items():
        if any(s.lower() in source or source in s.lower() for s in fault.sources if len(s) > 3):
            labels.add(label)
    return labels


def candidates(taxonomy: Taxonomy) -> list[str]:
    return [*taxonomy.labels, UNKNOWN]


def characterisation_scores(c: Characterisation, taxonomy: Taxonomy) -> tuple[dict[str, float], dict[str, list[str]],
                                                                                dict[str, list[str]]]:
    """Log-weights per cause from one characterisation, with the evidence and sources behind each."""
    scores = {label: 0.0 for label in candidates(taxonomy)}
    scores[UNKNOWN] = math.log(UNKNOWN_WEIGHT)
    evidence: dict[str, list[str]] = {label: [] for label in scores}
    sources: dict[str, list[str]] = {label: [] for label in scores}
    shares = channel_shares(c.anomaly)
    for label, fault in taxonomy.faults.items():
        share = sum(shares.get(ch, 0.0) for ch in set(fault.channels))
        share = min(share, 1.0)
        if share > 0.0:
            scores[label] += SIGNATURE_WEIGHT * share
            top = max((ch for ch in fault.channels if ch in shares and not ch.startswith("servo_")),
                      key=lambda ch: shares[ch], default=None)
            detail = describe_entry(c.anomaly, top) if top else None
            evidence[label].append(f"{share:.0%} of the anomaly's MD² is on channels this cause shows in"
                                   + (f"; {detail}" if detail else ""))
    if c.suspected is not None and c.suspected.label in scores:
        scores[c.suspected.label] += SUSPECT_WEIGHT * c.suspected.confidence
        evidence[c.suspected.label].append(
            f"Agent A suspects it ({c.suspected.confidence:.0%} confidence, {c.backend})")
    for case in c.retrieved:
        if case.label in scores and math.isfinite(case.score):
            scores[case.label] += CASE_WEIGHT * max(0.0, min(case.score, 1.0))
            lesson = f": {case.lesson}" if case.lesson else ""
            evidence[case.label].append(f"past confirmed case {case.case_id} (similarity {case.score:.2f}){lesson}")
            sources[case.label].append(f"case {case.case_id}")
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
    if characterisations:
        total[UNKNOWN] = math.log(UNKNOWN_WEIGHT)  # counted once, not once per characterisation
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
    """Likelihood factors from an operator's free text: observation phrases only (data/cues.toml)."""
    factor = cue_factor()
    return {label: factor ** len(phrases) for label, phrases in cue_matches(text).items() if label in taxonomy.faults}
