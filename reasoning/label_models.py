"""What the operator's confirmed cases teach of a cause, beyond the near-copies of each case.

A retrieved case speaks only for anomalies that look like it. Each confirmed case is also evidence of how its
cause shows in the rules' cues, so memory fits one model over all its cases: a multinomial logistic model of
the labels on the cues (:func:`aura.reasoning.cues`), pulled toward the taxonomy's own weights as its prior
(a cause the taxonomy does not know starts from nothing), ``unknown`` held at its fixed score; for a cause outside
the taxonomy also what the pilot found on the checks of its cases. What the fit says of each cause is a
:class:`~aura.common.schemas.LabelModel`; memory carries them in its ``aura.search/1`` replies, Agent A in its
characterisation, and both agents add them to the taxonomy's pattern scores in
:func:`aura.reasoning.rank` (a taught cause's findings become checks that confirm it).

Measured on the development season (EVALUATION.md), what the fit moves of a cause the taxonomy describes made
its dialogs worse: its hand-fitted pattern (118 simulated faults a seed) knows more than a handful of cases, so
``CATALOGUED`` keeps it out and those causes learn by their cases alone. Two guards keep a case from overriding
the evidence: a cause whose hand-set pattern speaks against the anomaly (its taxonomy score below ``AGAINST``)
takes no lift from what was learned, and a retrieved case of a cause the patterns rule out (``RULED_OUT`` nats
below the best) loses its weight, unless it is a twin of the anomaly (``TWIN``): the operator's reading of this
very signature, a correction the next anomaly like it must not repeat. A cause outside the taxonomy holds its fitted
weights only as far as its cases show the same cues (:func:`agreement`, ``AGREE``): one met on another thruster each
time has taught instances, not a pattern.
"""

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import msgspec

from aura.common.schemas import (
    Anomaly,
    LabelModel,
    PayloadError,
    SearchResult,
    decode,
    from_builtins,
)
from aura.common.taxonomy import UNKNOWN, Fault, Taxonomy
from aura.reasoning.families import by_family
from aura.reasoning.signature import cosine, ramp

# How strongly the taxonomy's weights hold (the L2 penalty per squared unit of weight change; each case counts
# one unit of log loss). Chosen on the development season (`aura bench learning --seed 7`), see EVALUATION.md.
STRENGTH = 0.03
# A cause whose own taxonomy score is below this (its contrary cues fire) takes no positive lift from learning.
AGAINST = -1.5
# A retrieved case's weight fades as its cause's pattern score falls this far (nats) below the best one's.
RULED_OUT = (4.0, 8.0)
TWIN = (0.95, 0.98)
# Which learned lifts a cause the taxonomy describes takes: "all", "down" (only what lowers it), or "none" (its
# hand-fitted pattern stands; the cases still count by similarity, and causes outside the taxonomy are learned).
CATALOGUED = "none"
# The fit reads at most this many cases of a cause, the most recent: its cost grows with them (a memory of 5,000
# cases took 38 s, past the half second Agent A waits for memory), and by then the prior hardly counts.
PER_CAUSE = 50
# A cause outside the taxonomy holds its fitted weights as far as its cases agree (:func:`agreement`): none below the
# first, in full from the second. On the development seasons a thruster spinning backwards, met on another thruster
# each time, gave 0.0-0.2; a lost trim weight 0.6-0.7 (EVALUATION.md, "A memory that never makes a diagnosis worse");
# compared by family (seasons 5-9 at a later tree), their pairs 0.0-0.78 (six of eight under 0.5) and 0.47-1.0.
AGREE = (0.25, 0.5)
# The rules take no lift of a described cause (CATALOGUED "none"), so a taught cause whose two cases or more agree
# this well is fitted against the described patterns as they stand: fitted together, a described cause gave way on
# the taught cause's cases in the fit only, and the taught cause stayed behind it in the ranking. One whose cases
# disagree would be read into every cause's anomalies (EVALUATION.md, "A stored case keeps its window's cues").
ALONE = 0.5
KEEP = 0.01  # weight changes smaller than this are left out of the payload
NOT_CAUSES = frozenset({UNKNOWN, "false_alarm"})


class Example(msgspec.Struct, frozen=True):
    label: str
    cues: dict[str, float]
    answers: dict[str, str] = {}  # what the pilot found on the checks asked in its dialog


def example_from_payload(payload: Mapping[str, Any]) -> Example | str | None:
    """A stored case payload as a (label, cues) example; None for a case that names no cause (a false alarm), or
    why it cannot be read: a case from an older version may lack its anomaly or carry another shape of it, and is
    left out of the fit (never out of memory)."""
    from aura.reasoning.stored_cues import case_cues

    label, raw = payload.get("label"), payload.get("anomaly")
    cid = str(payload.get("case_id", "?"))
    if not isinstance(label, str) or label in NOT_CAUSES:
        return None
    if not isinstance(raw, Mapping):
        return f"case {cid}: no anomaly to learn from"
    try:
        anomaly = from_builtins(dict(raw), Anomaly)
    except (PayloadError, msgspec.ValidationError, TypeError, ValueError) as exc:
        return f"case {cid}: its anomaly cannot be read ({exc})"
    found, _ = case_cues(anomaly, payload)  # the window cues its case kept (what is left out: window_problems)
    values = {k: v for k, v in found.items() if math.isfinite(v)}
    answers = payload.get("answers")
    said = {k: v for k, v in answers.items() if isinstance(k, str) and isinstance(v, str)} if isinstance(
        answers, Mapping) else {}
    return Example(label, values, said)


def examples_from_payloads(payloads: Iterable[Mapping[str, Any]]) -> tuple[list[Example], list[str]]:
    """Stored case payloads as examples, and what could not be read (one line per case left out, or per window cue
    left out of a case's example)."""
    found: list[Example] = []
    problems: list[str] = []
    for payload in payloads:
        example = example_from_payload(payload)
        if isinstance(example, Example):
            found.append(example)
            problems += window_problems(payload)
        elif example is not None:
            problems.append(example)
    return found, problems


def window_problems(payload: Mapping[str, Any]) -> list[str]:
    """What of a stored case's window cues cannot be read, and is left out of its example."""
    from aura.reasoning.stored_cues import stored_window

    return stored_window(payload)[1]


def latest(dated: Iterable[tuple[float, Example]], per_cause: int | None = None) -> list[Example]:
    """The ``per_cause`` (``PER_CAUSE``) most recently confirmed examples of each cause, oldest first."""
    per_cause = PER_CAUSE if per_cause is None else per_cause
    by_label: dict[str, list[tuple[float, Example]]] = {}
    for when, example in dated:
        by_label.setdefault(example.label, []).append((when, example))
    kept = [d for group in by_label.values() for d in sorted(group, key=lambda d: d[0])[-per_cause:]]
    return [example for _, example in sorted(kept, key=lambda d: d[0])]


def prepare() -> None:
    """Import what the fit needs (scipy takes most of a second the first time)."""
    import scipy.optimize  # noqa: F401


def fit(examples: Sequence[Example], taxonomy: Taxonomy, *, strength: float | None = None,
        unknown_score: float = 0.6) -> list[LabelModel]:
    """The per-cause weight changes that the confirmed cases ``examples`` teach, against the taxonomy's prior.

    Every described cause may move (a case of one cause is evidence against the others that took its
    probability); causes outside the taxonomy get a model from their cases alone. Contradictory cases (one
    signature confirmed as two causes) share the probability between them, as they should.
    """
    import numpy as np
    from scipy.optimize import minimize

    from aura.reasoning import CUES

    if not examples:
        return []
    strength = STRENGTH if strength is None else strength
    described = [k for k, f in taxonomy.faults.items() if not f.learned]
    outside = sorted({e.label for e in examples if e.label not in described})
    labels = [*described, *outside]
    index = {k: i for i, k in enumerate(labels)}
    x = np.array([[e.cues.get(c, 0.0) for c in CUES] for e in examples])
    y = np.array([index[e.label] for e in examples])
    w0 = np.array([[taxonomy.faults[k].cues.get(c, 0.0) if k in described else 0.0 for c in CUES] for k in labels])
    rows = np.arange(len(y))

    def loss(flat: Any, free: Any, strength: float) -> tuple[float, Any]:
        w = flat.reshape(w0.shape)
        s = np.concatenate([x @ w.T, np.full((len(y), 1), unknown_score)], axis=1)
        s = s - s.max(axis=1, keepdims=True)
        p = np.exp(s)
        p /= p.sum(axis=1, keepdims=True)
        onehot = np.zeros_like(p)
        onehot[rows, y] = 1.0
        nll = -float(np.log(np.maximum(p[rows, y], 1e-300)).sum())
        grad = ((p - onehot)[:, :-1].T @ x + 2.0 * strength * (w - w0)) * free[:, None]
        return nll + strength * float(((w - w0) ** 2).sum()), grad.ravel()

    every = np.ones(len(labels))
    fitted = minimize(loss, w0.ravel(), args=(every, strength), jac=True, method="L-BFGS-B").x.reshape(w0.shape)
    groups = {k: [e for e in examples if e.label == k] for k in outside}
    agreed_by = {k: agreement(group) for k, group in groups.items()}
    together = [k for k in outside if len(groups[k]) >= 2 and agreed_by[k] >= ALONE]
    if together and CATALOGUED == "none":
        alone = np.array([1.0 if k in together else 0.0 for k in labels])
        start = np.where(alone[:, None] > 0.0, w0, fitted)
        start[: len(described)] = w0[: len(described)]
        again = minimize(loss, start.ravel(), args=(alone, strength), jac=True,
                         method="L-BFGS-B").x.reshape(w0.shape)
        fitted[alone > 0.0] = again[alone > 0.0]
    counts = {k: sum(1 for e in examples if e.label == k) for k in labels}
    models = []
    for i, label in enumerate(labels):
        # a cause outside the taxonomy has no pattern but its cases': it holds only as far as they agree
        agreed = agreed_by.get(label, 1.0)
        held = ramp(agreed, AGREE)
        delta = {c: round(float(held * (fitted[i, j] - w0[i, j])), 3) for j, c in enumerate(CUES)
                 if abs(held * (fitted[i, j] - w0[i, j])) >= KEEP}
        findings = _findings([e for e in examples if e.label == label], taxonomy) if label in outside else {}
        if delta or findings:
            models.append(LabelModel(label=label, cases=counts[label], weights=delta, learned=label in outside,
                                     findings=findings, agreement=round(min(1.0, max(0.0, agreed)), 3)))
    return models


def agreement(examples: Sequence[Example]) -> float:
    """How far a cause's confirmed cases show the same cues: the mean cosine over each pair of their cues by family
    (each family's strongest, :mod:`aura.reasoning.families`), in [0, 1]; 1 for a single case (nothing yet says it
    varies). A taught cause whose cases share no cue (a thruster spinning backwards met on another thruster each
    time) has taught no pattern, only instances (EVALUATION.md, "A memory that never makes a diagnosis worse"); a lost
    trim weight met in two profiles lights other cues of the same families (its pairs 0.06-1.0 by cue, 0.47-1.0 by
    family on the development seasons 5-9; EVALUATION.md, "A taught cause on its 2nd encounter, run by run")."""
    if len(examples) < 2:
        return 1.0
    # compared on each family's strongest cue: one profile lights one cue of a kind, the next another
    # (EVALUATION.md, "A taught cause on its 2nd encounter, run by run")
    shown = [by_family({k: v for k, v in e.cues.items() if math.isfinite(v)}) for e in examples]
    total, pairs = 0.0, 0
    for i, a in enumerate(shown):
        for b in shown[i + 1:]:
            shared = [k for k in a if k in b]
            total += cosine([a[k] for k in shared], [b[k] for k in shared])
            pairs += 1
    return total / pairs


def agreeing(models: Iterable[LabelModel]) -> frozenset[str]:
    """The causes outside the taxonomy whose several cases agree (``AGREE[1]`` or more, :func:`agreement`): their
    cases are trusted as cases of a calibrated cause are on the whole (aura.reasoning.alike.probability)."""
    return frozenset(m.label for m in _causes(models) if m.learned and m.cases >= 2 and m.agreement >= AGREE[1])


def _findings(examples: Sequence[Example], taxonomy: Taxonomy) -> dict[str, str]:
    """What the pilot found of a cause: per catalogue check, the answer given on most of the cases where it was asked.
    Only a finding other than the normal answer tells the cause (:func:`with_learned`); a normal one says the check
    was tried, so that the dialog tries another (aura.services.agent_b.taught)."""
    out: dict[str, str] = {}
    for check_id, check in taxonomy.checks.items():
        given = [e.answers[check_id] for e in examples if e.answers.get(check_id) in check.answers]
        if not given:
            continue
        top = max(sorted(set(given)), key=given.count)
        if 2 * given.count(top) > len(given):
            out[check_id] = top
    return out


def from_replies(replies: Sequence[bytes]) -> list[LabelModel]:
    """The models memory's replies carry (the first reply that carries any: one memory's fit is one whole)."""
    for data in replies:
        try:
            result = decode(data, SearchResult)
        except PayloadError:
            continue
        if result.models:
            return list(result.models)
    return []


def _causes(models: Iterable[LabelModel]) -> list[LabelModel]:
    return [m for m in models if m.label not in NOT_CAUSES]


def lifts(found: Mapping[str, float], models: Iterable[LabelModel], prior: Mapping[str, float],
          taxonomy: Taxonomy) -> dict[str, float]:
    """What each cause's learned model adds to its pattern score for an anomaly with cues ``found``.

    ``prior`` is the taxonomy's own score per cause: where its contrary cues fire (below ``AGAINST``), nothing
    learned lifts it, though it may still lower it.
    """
    out: dict[str, float] = {}
    for model in _causes(models):
        lift = sum(w * found.get(cue, 0.0) for cue, w in model.weights.items() if math.isfinite(w))
        fault = taxonomy.faults.get(model.label)
        if fault is not None and not fault.learned:
            if CATALOGUED == "none":
                continue
            if CATALOGUED == "down" or prior.get(model.label, 0.0) < AGAINST:
                lift = min(lift, 0.0)
        out[model.label] = out.get(model.label, 0.0) + lift
    return out


def credence(score: float | None, best: float, similarity: float = 0.0) -> float:
    """How much a retrieved case of a cause with pattern score ``score`` may count (1 in full, 0 not at all):
    a case of a cause the patterns rule out, ``RULED_OUT`` nats behind the best, is a look-alike; but a twin of the
    anomaly (``TWIN`` similar) is the operator's reading of this very signature, and counts in full."""
    if score is None:
        return 1.0
    lo, hi = RULED_OUT
    kept = 1.0 - min(1.0, max(0.0, (best - score - lo) / (hi - lo)))
    return max(kept, min(1.0, max(0.0, (similarity - TWIN[0]) / (TWIN[1] - TWIN[0]))))


def with_learned(taxonomy: Taxonomy, models: Iterable[LabelModel]) -> Taxonomy:
    """The taxonomy with each cause an operator taught (a learned model's label) as a learned label, its findings
    the checks that confirm it (the answer each gave on its cases is what the catalogue then expects of it)."""
    faults, checks = dict(taxonomy.faults), dict(taxonomy.checks)
    for model in _causes(models):
        known = faults.get(model.label)
        if not model.learned or (known is not None and not known.learned):
            continue
        telling = {c: a for c, a in model.findings.items()
                   if c in checks and a in checks[c].answers and a != checks[c].normal}
        faults[model.label] = Fault(
            label=model.label, title=model.label.replace("_", " "), paper_class="other", learned=True,
            description=known.description if known else f"a cause an operator confirmed before ({model.cases} cases)",
            confirm=tuple(telling))
        for check_id, answer in telling.items():
            checks[check_id] = msgspec.structs.replace(checks[check_id],
                                                       expect={**checks[check_id].expect, model.label: answer})
    return Taxonomy(faults, checks)
