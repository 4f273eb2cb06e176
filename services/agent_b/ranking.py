"""The arithmetic of Agent B's reasoning: a belief over causes, updated by evidence, and the check to ask.

The belief is a probability per taxonomy label, plus ``unknown`` for a cause the taxonomy does not know.
An answer to a catalogue check updates it with Bayes' rule, using the catalogue's ``expect`` table as
the likelihood: a cause gives its expected answer with probability ``1 - noise`` (operators misread
things), every other answer sharing ``noise``; ``unknown`` is indifferent to every check. The check asked
next is the one whose answer is expected to shrink the belief's entropy the most.
"""

import math
import tomllib
from collections.abc import Iterable, Mapping
from functools import cache
from importlib.resources import files

import msgspec

from aura.common.taxonomy import UNKNOWN, Check, Taxonomy

FLOOR = 1e-6  # no cause is ever certain to be absent, except one the operator rejected


def normalise(weights: Mapping[str, float]) -> dict[str, float]:
    """Weights as probabilities; non-finite or negative weights count as zero."""
    clean = {k: (v if math.isfinite(v) and v > 0.0 else 0.0) for k, v in weights.items()}
    total = sum(clean.values())
    if total <= 0.0:
        return {k: 1.0 / len(clean) for k in clean} if clean else {}
    return {k: v / total for k, v in clean.items()}


def entropy(belief: Mapping[str, float]) -> float:
    return -sum(p * math.log2(p) for p in belief.values() if p > 0.0)


def likelihood(check: Check, label: str, answer: str, noise: float) -> float:
    """P(answer | label is the cause) for one catalogue check."""
    n = len(check.answers)
    if label == UNKNOWN:
        return 1.0 / n  # a cause nobody catalogued: no check speaks for or against it
    # A cause the check does not mention gives the normal answer, as checks.toml says.
    return 1.0 - noise if answer == check.expected_answer(label) else noise / (n - 1)


def update(belief: Mapping[str, float], check: Check, answer: str, noise: float) -> dict[str, float]:
    """The belief after the operator answered ``check`` with ``answer``."""
    if answer not in check.answers:
        raise ValueError(f"check {check.id} has answers {', '.join(check.answers)}; not {answer!r}")
    posterior = {label: p * likelihood(check, label, answer, noise) for label, p in belief.items()}
    return normalise({k: max(v, FLOOR) if belief[k] > 0.0 else 0.0 for k, v in posterior.items()})


def information_gain(belief: Mapping[str, float], check: Check, noise: float) -> float:
    """Expected reduction of the belief's entropy (bits) from asking ``check``."""
    before = entropy(belief)
    expected_after = 0.0
    for answer in check.answers:
        p_answer = sum(p * likelihood(check, label, answer, noise) for label, p in belief.items())
        if p_answer <= 0.0:
            continue
        posterior = normalise({label: p * likelihood(check, label, answer, noise) for label, p in belief.items()})
        expected_after += p_answer * entropy(posterior)
    return max(0.0, before - expected_after)


def best_check(
    belief: Mapping[str, float], taxonomy: Taxonomy, noise: float, asked: Iterable[str] = ()
) -> tuple[str | None, float]:
    """The catalogue check, not asked yet, that best separates the causes still in play, and its gain.

    Ties go to a check that confirms the leading cause, then to the catalogue's order, so the choice is
    deterministic. None when no check would tell the remaining causes apart.
    """
    done = set(asked)
    leader = max(belief, key=lambda k: belief[k]) if belief else UNKNOWN
    leader_checks = taxonomy.faults[leader].confirm if leader in taxonomy.faults else ()
    best: tuple[float, int, int, str] | None = None
    for order, check in enumerate(taxonomy.checks.values()):
        if check.id in done:
            continue
        gain = information_gain(belief, check, noise)
        key = (round(gain, 9), int(check.id in leader_checks), -order, check.id)
        if best is None or key > best:
            best = key
    if best is None or best[0] < 1e-4:
        return None, 0.0
    return best[3], best[0]


def confirming_check(label: str, taxonomy: Taxonomy, asked: Iterable[str] = ()) -> str | None:
    """The check that would confirm ``label``: its first confirming check not asked yet."""
    fault = taxonomy.faults.get(label)
    if fault is None:
        return None
    done = set(asked)
    for check_id in (*fault.confirm, *fault.rule_out):
        if check_id not in done:
            return check_id
    return fault.confirm[0] if fault.confirm else None


# --- the operator's free text (rules backend) ---------------------------------------------------------


class _Cues(msgspec.Struct):
    factor: float
    cues: dict[str, list[str]]


@cache
def _cues() -> _Cues:
    text = (files("aura.services.agent_b") / "data" / "cues.toml").read_text(encoding="utf-8")
    return msgspec.convert(tomllib.loads(text), _Cues)


def cue_matches(text: str) -> dict[str, list[str]]:
    """For each cause, the observation phrases of ``data/cues.toml`` found in an operator's text."""
    lowered = " ".join(text.lower().split())
    found: dict[str, list[str]] = {}
    for label, phrases in _cues().cues.items():
        hits = [p for p in phrases if p in lowered]
        if hits:
            found[label] = hits
    return found


def cue_factor() -> float:
    return _cues().factor
