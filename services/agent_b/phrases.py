"""The operator's free text, for the rules backend: the observation phrases of ``data/cues.toml`` it says or
denies, per cause. The belief's arithmetic is :mod:`aura.reasoning.belief`'s.
"""

import re
import tomllib
from functools import cache
from importlib.resources import files

import msgspec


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
