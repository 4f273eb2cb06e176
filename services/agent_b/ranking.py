"""The arithmetic of Agent B's reasoning: a belief over causes, updated by evidence, and the check to ask.

The belief is a probability per taxonomy label, plus ``unknown`` for a cause the taxonomy does not know;
a dialog starts from the ranking's, no cause held above ``MAX_PRIOR``. An answer to a catalogue check
updates it with Bayes' rule, using the catalogue's ``expect`` table as the likelihood: a cause gives its
expected answer but for ``noise``, the chance that the operator misses it (and answers the normal one);
a finding that is not there is a fifth as likely (see :func:`aura.common.reasoning.likelihood`);
``unknown`` is indifferent to every check. The check asked next is the one whose answer is expected to
shrink the belief's entropy the most. The likelihood and the information gain are
:mod:`aura.common.reasoning`'s, shared with Agent A.
"""

import math
import re
import tomllib
from collections.abc import Iterable, Mapping
from functools import cache
from importlib.resources import files

import msgspec

from aura.common import reasoning
from aura.common.reasoning import confirming_check, entropy, information_gain, likelihood
from aura.common.taxonomy import Check, Taxonomy

__all__ = ["MAX_PRIOR", "best_check", "confirming_check", "cue_factor", "cue_matches", "entropy", "held_below",
           "information_gain", "likelihood", "normalise", "update"]

FLOOR = 1e-6  # no cause is ever certain to be absent, except one the operator rejected


def normalise(weights: Mapping[str, float]) -> dict[str, float]:
    """Weights as probabilities; non-finite or negative weights count as zero."""
    clean = {k: (v if math.isfinite(v) and v > 0.0 else 0.0) for k, v in weights.items()}
    total = sum(clean.values())
    if total <= 0.0:
        return {k: 1.0 / len(clean) for k in clean} if clean else {}
    return {k: v / total for k, v in clean.items()}


# The most a dialog starts out believing of one cause. On the six development scenario files (runs of both
# phases), the rules backend's initial leaders held above 0.95 were right 117 times in 132 (89%), those held
# at 0.999 or more 59 in 61: sure beyond what an onset signature tells, and a cause held at 0.9999 outlasted
# three contrary answers from the operator. At or above reasoning.CONFIDENT, so that a leader can still be
# put to the operator at once. (Development post-distillation turns 1.591 -> 1.522; 0.92 and 0.9: 1.511.)
MAX_PRIOR = 0.95


def held_below(belief: Mapping[str, float], ceiling: float = MAX_PRIOR) -> dict[str, float]:
    """The belief with its leader held to ``ceiling``, the excess shared by the other causes in proportion
    to what they held (spread evenly, it would lift causes the evidence had all but ruled out)."""
    out = dict(belief)
    if not out:
        return out
    leader = max(out, key=lambda k: out[k])
    rest = sum(p for k, p in out.items() if k != leader)
    if out[leader] <= ceiling or rest <= 0.0:
        return out
    scale = (1.0 - ceiling) / rest
    return {k: ceiling if k == leader else p * scale for k, p in out.items()}


def update(belief: Mapping[str, float], check: Check, answer: str, noise: float,
           taxonomy: Taxonomy | None = None) -> dict[str, float]:
    """The belief after the operator answered ``check`` with ``answer`` (causes ``taxonomy`` does not
    describe, such as learned ones, are indifferent to it)."""
    if answer not in check.answers:
        raise ValueError(f"check {check.id} has answers {', '.join(check.answers)}; not {answer!r}")
    posterior = {label: p * likelihood(check, label, answer, noise, taxonomy) for label, p in belief.items()}
    return normalise({k: max(v, FLOOR) if belief[k] > 0.0 else 0.0 for k, v in posterior.items()})


# A check expected to remove less than this share of the belief's entropy is not worth the pilot's time:
# with none better left, the leading cause is put to the operator to confirm or reject. (Without it, a
# dialog whose last two causes no check separates went on asking checks that could not move them, to the
# turn limit.) A cause held CONFIDENT keeps the check that would verify it, however little it tells.
MIN_GAIN_SHARE = 0.2


def best_check(
    belief: Mapping[str, float], taxonomy: Taxonomy, noise: float, asked: Iterable[str] = ()
) -> tuple[str | None, float]:
    """The catalogue check, not asked yet, that brings the belief soonest to a cause the operator can confirm,
    and its gain (see :func:`aura.common.reasoning.best_check`). None when no check would tell the remaining
    causes apart (by MIN_GAIN_SHARE of what is still uncertain).
    """
    check, gain = reasoning.best_check(belief, taxonomy, asked, noise)
    sure = max(belief.values(), default=0.0) >= reasoning.CONFIDENT  # its check is the one that would verify it
    if check is not None and not sure and gain < MIN_GAIN_SHARE * entropy(belief):
        return None, gain
    return check, gain


# --- the operator's free text (rules backend) ---------------------------------------------------------


class _Cues(msgspec.Struct):
    factor: float
    cues: dict[str, list[str]]


@cache
def _cues() -> _Cues:
    text = (files("aura.services.agent_b") / "data" / "cues.toml").read_text(encoding="utf-8")
    return msgspec.convert(tomllib.loads(text), _Cues)


_WORD = re.compile(r"[a-z0-9']+")
_NEGATIONS = frozenset({"no", "not", "never", "without", "nothing", "isn't", "aren't", "wasn't", "doesn't",
                        "don't", "didn't", "nor", "neither", "none"})
NEGATION_REACH = 3  # "no sign of a leak": a negation this many words before a phrase turns it around


def _words(text: str) -> list[str]:
    return _WORD.findall(text.lower().replace("’", "'"))


def cue_matches(text: str) -> dict[str, tuple[list[str], list[str]]]:
    """For each cause, the observation phrases of ``data/cues.toml`` in an operator's text: (said, denied).

    Phrases match whole words ("current" is not in "currently"); one with a negation just before it
    ("no leak", "not caught on anything") counts against its cause.
    """
    words = _words(text)
    found: dict[str, tuple[list[str], list[str]]] = {}
    for label, phrases in _cues().cues.items():
        said: list[str] = []
        denied: list[str] = []
        for phrase in phrases:
            target = _words(phrase)
            n = len(target)
            for i in range(len(words) - n + 1):
                if words[i:i + n] == target:
                    negated = any(w in _NEGATIONS for w in words[max(0, i - NEGATION_REACH):i])
                    (denied if negated else said).append(phrase)
                    break
        if said or denied:
            found[label] = (said, denied)
    return found


def cue_factor() -> float:
    return _cues().factor
