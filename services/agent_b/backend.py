"""Agent B's reasoning backends: what the dialog asks of a reasoner, and the deterministic one.

A reasoner formulates knowledge searches, ranks causes, and reads the operator's free text as
likelihood factors. It never acts: it returns data that the dialog weighs. Each answer says which
backend produced it.
"""

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Literal, Protocol

from aura.common.schemas import Characterisation
from aura.common.taxonomy import Taxonomy
from aura.services.agent_b import rules
from aura.services.agent_b.rules import Grounding, Query, Ranking

TextKind = Literal["context", "challenge"]

CHALLENGE_FACTOR = 0.5  # a challenged leader keeps half its weight: the operator doubts it, nothing more


@dataclass(frozen=True)
class Interpretation:
    """How a reasoner reads one operator message: likelihood factors per cause, a note, the backend."""

    factors: dict[str, float]
    note: str
    backend: str


class Reasoner(Protocol):
    def formulate(self, c: Characterisation, ranking: Ranking, taxonomy: Taxonomy,
                  limit: int) -> tuple[list[Query], str]: ...

    def rank(self, characterisations: Sequence[Characterisation], groundings: Sequence[Grounding],
             taxonomy: Taxonomy) -> tuple[Ranking, str]: ...

    def interpret(self, text: str, kind: TextKind, belief: Mapping[str, float],
                  taxonomy: Taxonomy) -> Interpretation: ...


def rules_reading(text: str, kind: TextKind, belief: Mapping[str, float], taxonomy: Taxonomy,
                  backend: str = rules.BACKEND) -> Interpretation:
    factors = rules.context_factors(text, taxonomy)
    notes = [f"{label}: x{f:g}" for label, f in sorted(factors.items())]
    if kind == "challenge" and belief:
        leader = max(belief, key=lambda k: belief[k])
        factors[leader] = factors.get(leader, 1.0) * CHALLENGE_FACTOR
        notes.append(f"{leader} challenged: x{CHALLENGE_FACTOR:g}")
    note = "; ".join(notes) if notes else "no observation the rules recognise"
    return Interpretation(factors, note, backend)


class RulesReasoner:
    """The deterministic backend, the embedded default and every LLM step's fallback."""

    backend = rules.BACKEND

    def formulate(self, c: Characterisation, ranking: Ranking, taxonomy: Taxonomy,
                  limit: int) -> tuple[list[Query], str]:
        return rules.queries(c, ranking, taxonomy, limit), self.backend

    def rank(self, characterisations: Sequence[Characterisation], groundings: Sequence[Grounding],
             taxonomy: Taxonomy) -> tuple[Ranking, str]:
        return rules.prior(characterisations, groundings, taxonomy), self.backend

    def interpret(self, text: str, kind: TextKind, belief: Mapping[str, float], taxonomy: Taxonomy) -> Interpretation:
        return rules_reading(text, kind, belief, taxonomy)
