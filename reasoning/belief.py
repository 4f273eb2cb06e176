"""Belief over causes: the ranking's prior, Bayes' rule on the operator's answers, and the check to ask.

The belief is a probability per taxonomy label, plus ``unknown`` for a cause the taxonomy does not know.
An answer to a catalogue check updates it with Bayes' rule, the catalogue's ``expect`` table being the
likelihood: a cause gives its expected answer but for ``noise``, the chance that the operator misses it (and
answers the normal one); a finding that is not there is ``FALSE_FINDING_SHARE`` of that; a cause the
catalogue cannot speak for answers as a cause drawn from the taxonomy would. The check asked next is the one
expected to shrink the belief's entropy the most. Agent A ranks with :func:`rank`; Agent B's dialog starts
from a ranking held below ``MAX_PRIOR`` and replays the operator's answers with :func:`update`.
"""

import math
from collections.abc import Iterable, Mapping, Sequence

import msgspec

from aura.common.schemas import Anomaly, CheckAnswer, Hypothesis, LabelModel, RetrievedCase
from aura.common.taxonomy import UNKNOWN, Check, Taxonomy
from aura.reasoning import alike, label_models, standing, twins
from aura.reasoning.cases import DEFAULT_WEIGHTS, Weights, relevant
from aura.reasoning.clues import CUE_TEXT, cues
from aura.reasoning.signature import clamp, ramp

CONFIDENT = 0.9  # the paper's confirmation level: a cause held this sure is one the operator is asked to confirm
VERIFY_GAIN_SHARE = 0.5  # a confident cause's own check is asked if it tells at least this share of the best one's


class Scored(msgspec.Struct, kw_only=True):
    """One cause with its belief, the evidence for it, and what supports it."""

    label: str
    probability: float
    score: float
    evidence: list[str] = []
    sources: list[str] = []  # case ids first, then the taxonomy's sources
    test: str | None = None


def _softmax(scores: Mapping[str, float]) -> dict[str, float]:
    top = max(scores.values())
    raw = {k: math.exp(v - top) for k, v in scores.items()}
    total = sum(raw.values())
    return {k: v / total for k, v in raw.items()}


def indifferent(label: str, taxonomy: Taxonomy | None) -> bool:
    """A cause the catalogue cannot speak for: ``unknown``, or (given the taxonomy) one it does not describe,
    such as a cause an operator taught, whose answers to the checks nobody catalogued."""
    if label == UNKNOWN:
        return True
    fault = taxonomy.faults.get(label) if taxonomy is not None else None
    return taxonomy is not None and (fault is None or fault.learned)


# An operator overlooks a sign that is there more often than they report one that is not (a snagged tether
# felt slack is likelier than a free one felt caught): a finding that is not there is this share as likely.
FALSE_FINDING_SHARE = 0.2


def likelihood(check: Check, label: str, answer: str, noise: float, taxonomy: Taxonomy | None = None) -> float:
    """P(answer | label is the cause): the catalogue's expected answer, misread.

    ``noise`` is the chance of missing what the check shows under this cause (the normal answer comes
    back); reporting a finding that is not there, ``FALSE_FINDING_SHARE`` of that, is shared among the
    other abnormal answers. A cause the catalogue cannot speak for (see :func:`indifferent`) answers as a
    cause drawn at random from the taxonomy would: mostly the normal answer, and the one a catalogued cause
    predicts about as rarely as that cause is one of many. Without the taxonomy, every answer alike.
    """
    n = len(check.answers)
    if n < 2:
        return 1.0
    if indifferent(label, taxonomy) and label not in check.expect:  # (a taught cause's findings are expected)
        described = [k for k, f in taxonomy.faults.items() if not f.learned] if taxonomy is not None else []
        if not described:
            return 1.0 / n
        if label != UNKNOWN:  # a taught cause is none of the catalogued ones: it is as likely as they are to show
            # nothing, but no likelier to show one of their findings than any other (measured: EVALUATION.md, "The
            # check that tells a taught cause")
            normal = sum(likelihood(check, k, check.normal, noise) for k in described) / len(described)
            return normal if answer == check.normal else (1.0 - normal) / (n - 1)
        return sum(likelihood(check, k, answer, noise) for k in described) / len(described)
    expected = check.expected_answer(label)
    false_finding = FALSE_FINDING_SHARE * noise
    if expected == check.normal:
        return 1.0 - false_finding if answer == expected else false_finding / (n - 1)
    if answer == check.normal:
        return noise
    others = n - 2  # the abnormal answers besides the expected one
    if answer == expected:
        return 1.0 - noise - (false_finding if others else 0.0)
    return false_finding / others


def entropy(belief: Mapping[str, float]) -> float:
    return -sum(p * math.log2(p) for p in belief.values() if p > 0.0)


def information_gain(belief: Mapping[str, float], check: Check, noise: float = 0.1,
                     taxonomy: Taxonomy | None = None) -> float:
    """Expected entropy reduction (bits) of the belief from asking ``check``."""
    after = 0.0
    for answer in check.answers:
        joint = {k: p * likelihood(check, k, answer, noise, taxonomy) for k, p in belief.items()}
        p_answer = sum(joint.values())
        if p_answer > 0.0:
            after += p_answer * entropy({k: v / p_answer for k, v in joint.items()})
    return max(0.0, entropy(belief) - after)


def best_check(belief: Mapping[str, float], taxonomy: Taxonomy, asked: Iterable[str] = (),
               noise: float = 0.1) -> tuple[str | None, float]:
    """The check not asked yet that best separates the causes in ``belief``, and its expected gain; but for a
    cause already held CONFIDENT, the check that would verify it (the operator is asked to confirm it, and
    this is what they would look at), while one of its confirming checks is left that tells anything.

    Ties go to a check that confirms the leading cause, then to the catalogue's order. The gain is
    reckoned first over the causes the catalogue speaks for (see :func:`indifferent`), since any check
    seems to tell something of a cause whose answers are unknown; only when those are settled, over all.
    """
    described = {k: p for k, p in belief.items() if not indifferent(k, taxonomy)}
    total = sum(described.values())
    if 0.0 < total < sum(belief.values()):
        found = _best_check({k: p / total for k, p in described.items()}, taxonomy, asked, noise)
        if found[0] is not None:
            return found
    return _best_check(belief, taxonomy, asked, noise)


def _best_check(belief: Mapping[str, float], taxonomy: Taxonomy, asked: Iterable[str],
                noise: float) -> tuple[str | None, float]:
    done = set(asked)
    leader = max(belief, key=lambda k: belief[k]) if belief else UNKNOWN
    confirming = set(taxonomy.faults[leader].confirm) if leader in taxonomy.faults else set()
    order = {c: i for i, c in enumerate(taxonomy.checks)}
    gains = {c.id: round(information_gain(belief, c, noise, taxonomy), 9)
             for c in taxonomy.checks.values() if c.id not in done}
    best_id = max(gains, key=lambda c: (gains[c], int(c in confirming), -order[c]), default=None)
    if best_id is None or gains[best_id] < 1e-4:
        return None, 0.0
    if belief[leader] >= CONFIDENT:  # a cause the operator is asked to confirm: the check that would verify it,
        # unless it tells much less than another (the belief may be wrong, and then that one finds out sooner)
        verifying = [c for c in confirming if c in gains and taxonomy.checks[c].expected_answer(leader)
                     != taxonomy.checks[c].normal]
        verify = max(verifying, key=lambda c: (gains[c], -order[c]), default=None)
        if verify is not None and gains[verify] >= VERIFY_GAIN_SHARE * gains[best_id]:
            return verify, gains[verify]
    return best_id, gains[best_id]


def confirming_check(label: str, taxonomy: Taxonomy, asked: Iterable[str] = ()) -> str | None:
    """The catalogue check that would confirm ``label``: its first confirming check not asked yet."""
    fault = taxonomy.faults.get(label)
    if fault is None:
        return None
    done = set(asked)
    return next((c for c in (*fault.confirm, *fault.rule_out) if c not in done), None)


def rank(
    anomaly: Anomaly,
    taxonomy: Taxonomy,
    cases: Sequence[RetrievedCase] = (),
    answers: Sequence[CheckAnswer] = (),
    weights: Weights = DEFAULT_WEIGHTS,
    *,
    models: Sequence[LabelModel] = (),
) -> list[Scored]:
    """Every taxonomy label (and ``unknown``, and any label a past case or a learned model taught) ranked, best
    first. ``models``: what memory's confirmed cases taught of each cause (see aura.reasoning.label_models)."""
    found = cues(anomaly)
    scores: dict[str, float] = {}
    evidence: dict[str, list[str]] = {}
    for label, fault in taxonomy.faults.items():
        terms = [(w * found.get(cue, 0.0), cue) for cue, w in fault.cues.items()]
        scores[label] = sum(t for t, _ in terms)
        evidence[label] = [f"{CUE_TEXT.get(cue, cue)} ({found.get(cue, 0.0):.2f})"
                           for t, cue in sorted(terms, reverse=True) if t >= 0.1]
    taught = {m.label: m.cases for m in models}
    for label, lift in label_models.lifts(found, models, scores, taxonomy).items():
        scores[label] = scores.get(label, 0.0) + lift
        if abs(lift) >= 0.1 or label not in evidence:
            evidence.setdefault(label, []).append(
                f"what {taught[label]} confirmed case(s) taught of this cause ({lift:+.1f})")
    best_pattern = max(scores.values(), default=0.0)
    patterns = {k: v for k, v in scores.items() if k in taxonomy.faults}
    scores[UNKNOWN] = weights.unknown_score
    evidence[UNKNOWN] = []
    cited: dict[str, list[str]] = {}
    near = relevant(cases, weights)
    nearest: dict[str, float] = {}
    for case in near:
        nearest.setdefault(case.label, case.score)
    lead = max(patterns, key=lambda k: patterns[k], default=None)
    for case in near:
        if case.label == "false_alarm":
            continue
        # a case of a cause the patterns rule out is a look-alike: it loses its weight
        credence = label_models.credence(None if indifferent(case.label, taxonomy) else scores.get(case.label),
                                         best_pattern, case.score)
        scores.setdefault(case.label, 0.0)
        evidence.setdefault(case.label, [])
        # the best case counts fully, further ones with the same label a little less each
        n = len(cited.setdefault(case.label, []))
        capped = twins.calibrated(case, lead)  # what caps the case (a twin of a correction the patterns repeat: none)
        if n == 0:  # this signature, as the operator read it: it inherits the pattern that fits it best,
            # fully for a twin of this anomaly, not at all for one just past the relevance floor or no nearer
            # than the nearest case of another cause (the cases cannot tell those two apart: the patterns must)
            floor = max([weights.min_case_score, *(v for k, v in nearest.items() if k != case.label)])
            if case.score >= label_models.TWIN[0]:  # a twin is the operator's reading of this very signature
                floor = weights.min_case_score
            closeness = clamp((case.score - floor) / max(1e-9, 1.0 - weights.min_case_score))
            if capped is not None:  # and only as far as a case this alike is of the anomaly's cause
                closeness *= ramp(capped, weights.alike_ramp)
            scores[case.label] = max(scores[case.label], credence * closeness * best_pattern)
        # what the calibration says a case this alike means can only take from what its similarity gives
        trust = ramp(case.score, weights.case_ramp)
        if capped is not None:
            trust = min(trust, ramp(capped, weights.alike_ramp))
        trust *= standing.beyond_leaders_case(case, lead, nearest, weights.case_ramp)
        scores[case.label] += credence * weights.case_weight * trust / (1 + n)
        cited[case.label].append(case.case_id)
        means = "" if case.alike is None else f"; {case.alike:.0%} of anomalies this alike share its cause"
        evidence[case.label].append(f"operator-confirmed case {case.case_id} (similarity {case.score:.2f}{means})")
    for label, lead in alike.held_to_look_alikes(scores, [c for c in near if c.label != "false_alarm"], patterns,
                                                 label_models.TWIN[1]).items():
        if scores[label] >= scores[lead]:  # held just behind, so the leader stays first and neither is sure
            scores[label] = scores[lead] - 1e-6
            evidence[label].append(f"held level with {lead}: its cases this alike are often that cause")
    belief = _softmax(scores)
    for answer in answers:
        check = taxonomy.checks.get(answer.check)
        if check is None or answer.value not in check.answers:
            continue  # not a catalogue answer: it says nothing the likelihood model knows
        belief = {k: p * likelihood(check, k, answer.value, weights.noise, taxonomy) for k, p in belief.items()}
        total = sum(belief.values())
        belief = {k: v / total for k, v in belief.items()}
        for label in belief:
            if label != UNKNOWN and check.expected_answer(label) == answer.value and label in taxonomy.faults:
                evidence[label].append(f"{check.title}: {answer.value}")
    asked = [a.check for a in answers]
    out = []
    for label, p in belief.items():
        known = taxonomy.faults.get(label)
        sources = [*cited.get(label, []), *(known.sources if known else ())]
        out.append(Scored(label=label, probability=p, score=scores[label], evidence=evidence[label],
                          sources=sources, test=confirming_check(label, taxonomy, asked)))
    out.sort(key=lambda s: (-s.probability, s.label))
    return out


def belief_of(ranked: Iterable[Scored]) -> dict[str, float]:
    return {s.label: s.probability for s in ranked}


def hypotheses(ranked: Sequence[Scored], limit: int = 5) -> list[Hypothesis]:
    """The ranking as dialog hypotheses (labels that fit the payload's label pattern only)."""
    out = []
    for s in ranked[:limit]:
        try:
            out.append(msgspec.convert({"label": s.label, "probability": clamp(s.probability),
                                        "evidence": s.evidence[:6], "sources": s.sources[:6], "test": s.test},
                                       Hypothesis))
        except msgspec.ValidationError:
            continue
    return out


# --- the dialog's belief (Agent B) ---------------------------------------------------------------------

FLOOR = 1e-6  # no cause is ever certain to be absent, except one the operator rejected


def normalise(weights: Mapping[str, float]) -> dict[str, float]:
    """Weights as probabilities; non-finite or negative weights count as zero."""
    clean = {k: (v if math.isfinite(v) and v > 0.0 else 0.0) for k, v in weights.items()}
    total = sum(clean.values())
    if total <= 0.0:
        return {k: 1.0 / len(clean) for k in clean} if clean else {}
    return {k: v / total for k, v in clean.items()}


# The most a dialog starts out believing of one cause: the rules backend's onset leaders are surer than an onset
# signature tells (a cause held at 0.9999 outlasted three contrary answers from the operator); at or above
# CONFIDENT, so that a leader can still be put to the operator at once. Measured: EVALUATION.md ("How sure a
# dialog starts").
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


def next_check(
    belief: Mapping[str, float], taxonomy: Taxonomy, noise: float, asked: Iterable[str] = ()
) -> tuple[str | None, float]:
    """The catalogue check, not asked yet, that brings the belief soonest to a cause the operator can confirm,
    and its gain (see :func:`best_check`). None when no check would tell the remaining causes apart (by
    MIN_GAIN_SHARE of what is still uncertain): the leader is then put to the operator.
    """
    check, gain = best_check(belief, taxonomy, asked, noise)
    sure = max(belief.values(), default=0.0) >= CONFIDENT  # its check is the one that would verify it
    if check is not None and not sure and gain < MIN_GAIN_SHARE * entropy(belief):
        return None, gain
    return check, gain
