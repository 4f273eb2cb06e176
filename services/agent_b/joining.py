"""One fault, one session: when a new anomaly joins a session that is open, and when it opens its own.

A later anomaly is more evidence on the open session's fault only if it looks like that fault and the
operator is still working on it. So it joins an open session of its vehicle when both hold:

- its signature is alike: :func:`aura.reasoning.similarity` to one of the session's anomalies is at
  least ``similarity`` (by default the score at which memory's past case counts as the same fault);
- the session is not quiet: no more than ``quiet_s`` of vehicle time have passed since the session's last
  sign of life (its opening, or the operator's latest turn).

Otherwise it opens a session of its own, and both stay open: an unanswered false alarm never swallows the
real fault that follows, and its ranking never dominates the real fault's.
"""

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Protocol, TypeVar

from aura import reasoning
from aura.common.schemas import Anomaly, Characterisation, DialogTurn


class OpenSession(Protocol):
    """What the rule reads of a session (agent_b's Session)."""

    session: str
    characterisations: list[Characterisation]
    transcript: list[DialogTurn]


S = TypeVar("S", bound=OpenSession)


@dataclass(frozen=True)
class JoinRule:
    similarity: float = reasoning.DEFAULT_WEIGHTS.min_case_score
    quiet_s: float = 120.0


@dataclass(frozen=True)
class Verdict:
    joins: bool
    why: str
    similarity: float = 0.0


def last_activity(session: OpenSession) -> float:
    """Vehicle time of the session's last sign of life: its first anomaly, or the operator's latest turn."""
    opened = session.characterisations[0].t if session.characterisations else 0.0
    said = [turn.t for turn in session.transcript if turn.who == "operator"]
    return max([opened, *said])


def best_similarity(anomaly: Anomaly, session: OpenSession) -> float:
    return max((reasoning.similarity(anomaly, c.anomaly) for c in session.characterisations), default=0.0)


def verdict(session: OpenSession, c: Characterisation, rule: JoinRule) -> Verdict:
    """Does characterisation ``c`` join ``session``? Says why either way (for the log)."""
    quiet = c.t - last_activity(session)
    if quiet > rule.quiet_s:
        return Verdict(False, f"session {session.session} has been quiet for {quiet:.0f} s (> {rule.quiet_s:.0f} s)")
    alike = best_similarity(c.anomaly, session)
    if alike < rule.similarity:
        return Verdict(False, f"its signature is unlike session {session.session}'s ({alike:.2f} < "
                              f"{rule.similarity:.2f})", alike)
    return Verdict(True, f"alike ({alike:.2f}) and the session is active", alike)


def session_to_join(candidates: Iterable[S], c: Characterisation, rule: JoinRule,
                    named: str | None = None) -> tuple[S | None, list[str]]:
    """The open session ``c`` joins (the one Agent A named if it qualifies, else the most alike), or None; and
    why each candidate was passed over."""
    passed: list[str] = []
    best: tuple[float, S] | None = None
    for session in candidates:
        v = verdict(session, c, rule)
        if not v.joins:
            passed.append(v.why)
            continue
        if session.session == named:
            return session, passed
        if best is None or v.similarity > best[0]:
            best = (v.similarity, session)
    return (best[1] if best else None), passed
