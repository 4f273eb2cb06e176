"""How alike two anomalies are, said as what it means: the probability that they share a cause.

A raw :func:`~aura.reasoning.cases.similarity` of 0.95 means different things for different causes: on the
development spread, a magnetic bias's neighbours that near are always magnetic biases, while a snagged tether's
are a current or a drag three times in ten (the same onset: the vehicle pushed off its way with its outputs
held). So the calibration (``data/alike.toml``, written by `aura calibrate-alike` from development dives, never
the benches') maps the two halves of the similarity, where MD² sits and which cues show, to the probability
that the anomaly's cause is the case's: a logistic model per case label, shrunk toward one for all labels (a
label it never saw, such as a cause an operator taught, is trusted as the least reliable label it did see). It also
names each label's look-alikes: the causes its near neighbours turned out to be when they were not it. Where the
patterns lead with one of them, a case that is no twin and not surely of its own cause is held level with that leader
(:func:`held_to_look_alikes`): near-identical signatures of two causes become a question, not a confident lead.
"""

import math
from collections.abc import Mapping, Sequence
from functools import cache
from importlib.resources import files

import msgspec

from aura.common.schemas import RetrievedCase
from aura.common.tomlfile import parse_toml
from aura.reasoning.signature import clamp

# Near 1 a similarity's last hundredths mean the most (a twin of the case, or a look-alike): each half enters also
# as -log(1 - x + NEAR_EPS), which rises steeply there.
NEAR_EPS = 0.02


def inputs(where: float, shown: float) -> tuple[float, float, float, float, float]:
    """The model's inputs: a constant, the two halves, and the same halves as they near 1."""
    return (1.0, where, shown, -math.log(1.0 - where + NEAR_EPS), -math.log(1.0 - shown + NEAR_EPS))


class Model(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """The log-odds of a shared cause, a weight per input of :func:`inputs` (the weights of the halves are not
    negative: a nearer case never means less)."""

    bias: float
    where: float
    shown: float
    where_near: float = 0.0
    shown_near: float = 0.0

    def probability(self, where: float, shown: float) -> float:
        weights = (self.bias, self.where, self.shown, self.where_near, self.shown_near)
        z = sum(w * x for w, x in zip(weights, inputs(clamp(where), clamp(shown)), strict=True))
        return 1.0 / (1.0 + math.exp(-z)) if z > -700.0 else 0.0


class Calibration(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    version: int
    fitted_on: str  # the development material it was fitted on
    relevant: float  # fitted on pairs at least this alike (memory's relevance floor)
    overall: Model
    labels: dict[str, Model] = {}
    # per case label: the share of its near neighbours (``near`` alike or more) of each other cause
    lookalikes: dict[str, dict[str, float]] = {}
    near: float = 0.9


@cache
def load() -> Calibration:
    return parse((files("aura.reasoning") / "data" / "alike.toml").read_text(encoding="utf-8"))


def parse(text: str, name: str = "alike.toml") -> Calibration:
    found = parse_toml(text, Calibration, f"data file {name}")
    models = [found.overall, *found.labels.values()]
    if not all(math.isfinite(v) for m in models for v in msgspec.structs.astuple(m)):
        raise ValueError(f"data file {name} is malformed: a model's weight is not a finite number")
    return found


def probability(where: float, shown: float, label: str, calibration: Calibration | None = None, *,
                agrees: bool = False) -> float:
    """The probability that an anomaly has the cause of a confirmed case of ``label``, from the two halves of their
    similarity (:func:`~aura.reasoning.cases.components`).

    A label the calibration never saw (a cause an operator taught) is trusted as the least reliable label it did
    see: nothing says its neighbours share its cause, and a taught cause whose signature differs from one case to
    the next (a thruster spinning backwards, met on another thruster each time) has cases alike to any cause's.
    Measured on the development seasons (EVALUATION.md, "Where a second encounter loses its points"). But a taught
    cause whose several cases show the same cues (``agrees``, aura.reasoning.label_models.agreeing: a lost trim weight)
    is trusted as the calibrated labels are on the whole: its cases 0.8 alike or more were of its cause 12 times in 12
    on the development seasons, where the least reliable label's model said 0.1-0.4 (EVALUATION.md, "A memory that
    never makes a diagnosis worse").
    """
    found = calibration or load()
    if not (math.isfinite(where) and math.isfinite(shown)):
        return 0.0
    model = found.labels.get(label)
    if model is not None:
        return model.probability(where, shown)
    if found.labels and not agrees:
        return min(m.probability(where, shown) for m in found.labels.values())
    return found.overall.probability(where, shown)


# A case less likely than this to share the anomaly's cause does not lift its label past the cause the patterns
# lead with, where the calibration lists that cause among the label's look-alikes: the two share an onset, and a
# check must tell them apart. Chosen on the development seasons (EVALUATION.md).
AMBIGUOUS = 0.9


def held_to_look_alikes(scores: Mapping[str, float], cases: Sequence[RetrievedCase], patterns: Mapping[str, float],
                        twin: float, calibration: Calibration | None = None) -> dict[str, str]:
    """The labels whose cases may not lift them past the patterns' leader, each with that leader: a case of a
    label whose near neighbours are often the leader's cause, no twin of the anomaly (``twin`` alike or more) and
    less than ``AMBIGUOUS`` likely to share its cause."""
    if not patterns:
        return {}
    lead = max(patterns, key=lambda k: patterns[k])
    looks = (calibration or load()).lookalikes
    held: dict[str, str] = {}
    for label in sorted({c.label for c in cases}):
        mine = [c for c in cases if c.label == label]
        likely = max((c.alike for c in mine if c.alike is not None), default=None)
        if (label == lead or label not in scores or lead not in looks.get(label, {}) or likely is None
                or likely >= AMBIGUOUS or any(c.score >= twin for c in mine)):
            continue
        held[label] = lead
    return held
