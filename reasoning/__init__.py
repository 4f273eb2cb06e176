"""The deterministic reasoning both agents share: facts from an anomaly, causes ranked, checks chosen.

Named "rules (deterministic)" wherever its output appears. Its only inputs are the ``aura.anomaly/1``
payload, the operator-confirmed cases memory retrieved (their labels, ids and similarity, never their
text), and the operator's answers to catalogue checks. Nothing else, and no free text, moves a score, so
a lesson or a document that tries to give orders changes nothing here.

1. :mod:`~aura.reasoning.clues` reads the signature (:mod:`~aura.reasoning.signature`) into a few numbers in
   [0, 1]: how much of MD² sits on the heading, whether the heading moved without a yaw rate, whether one
   thruster output stands out, and so on; :mod:`~aura.reasoning.words` says the signature in plain words.
2. Each fault in ``faults.toml`` weighs those cues (its ``cues`` table); the weighted sum is a score and
   ``exp(score)`` a prior. A past case with the same label multiplies it by ``exp(case_weight * r)``, where
   ``r`` rises from 0 to 1 as its similarity (:mod:`~aura.reasoning.cases`) crosses ``case_ramp``
   (`aura calibrate-cases` measures both); and since the operator confirmed that label for an anomaly this
   alike, the label is credited with the best-fitting pattern's score in proportion to how close the case is
   (and how much closer than any case of another cause), so that a learned cause (or one the patterns miss)
   is not outweighed by the pattern the operator already overruled. What memory's cases taught of each cause
   (its models, :mod:`~aura.reasoning.label_models`) adds to the patterns, and a case of a cause the patterns
   rule out loses its weight unless it is a twin of the anomaly. Where a case says how likely it is to share the
   anomaly's cause (:mod:`~aura.reasoning.alike`, calibrated on development dives), ``r`` and the credit are
   at most what that gives (``alike_ramp``).
3. An answer to a catalogue check updates the belief with Bayes' rule (:mod:`~aura.reasoning.belief`), the
   catalogue's ``expect`` table being the likelihood (an operator misses a sign more often than they report
   one that is not there). The next check is the one expected to shrink the belief's entropy the most.

The names below are the package's interface; the modules hold one job each.
"""

from aura.reasoning.belief import (
    CONFIDENT,
    FALSE_FINDING_SHARE,
    MAX_PRIOR,
    MIN_GAIN_SHARE,
    VERIFY_GAIN_SHARE,
    Scored,
    belief_of,
    best_check,
    confirming_check,
    entropy,
    held_below,
    hypotheses,
    indifferent,
    information_gain,
    likelihood,
    next_check,
    normalise,
    rank,
    update,
)
from aura.reasoning.cases import (
    DEFAULT_WEIGHTS,
    Weights,
    body_shares,
    case_from_hit,
    compared_shares,
    relevant,
    similarity,
)
from aura.reasoning.clues import CONDITION_CUES, CUE_TEXT, CUES, SIMILARITY_CUES, WINDOW_CUES, cues
from aura.reasoning.signature import DRAW_CHANNEL, FLOORS, SCALES, ordered_signature, shares, significant
from aura.reasoning.words import fact, facts, held_fact

__all__ = [
    "CONDITION_CUES", "CONFIDENT", "CUES", "CUE_TEXT", "DEFAULT_WEIGHTS", "DRAW_CHANNEL", "FALSE_FINDING_SHARE",
    "FLOORS", "MAX_PRIOR", "MIN_GAIN_SHARE", "SCALES", "SIMILARITY_CUES", "VERIFY_GAIN_SHARE", "WINDOW_CUES",
    "Scored", "Weights", "belief_of", "best_check", "body_shares", "case_from_hit", "compared_shares",
    "confirming_check", "cues", "entropy", "fact", "facts", "held_below", "held_fact", "hypotheses", "indifferent",
    "information_gain", "likelihood", "next_check", "normalise", "ordered_signature", "rank", "relevant", "shares",
    "significant", "similarity", "update",
]
