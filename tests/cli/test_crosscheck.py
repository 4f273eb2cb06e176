"""The check across logs: each log held out of a model of the others, and the widening it needs."""

from collections.abc import Sequence

import numpy as np

from aura.crosscheck import POOLED, cross_check, merged
from aura.services.detector.model import Accumulator, NormativeModel, fit

CHANNELS = ("vn", "ve")


def _log(spread: float, seed: int) -> dict[str, Accumulator]:
    acc = Accumulator(len(CHANNELS))
    acc.add(np.random.default_rng(seed).normal(0.0, spread, size=(2000, len(CHANNELS))))
    return {POOLED: acc}


def _model(sums: dict[str, Accumulator]) -> NormativeModel:
    rest = dict(sums)
    return fit(rest.pop(POOLED), CHANNELS, frame="vectored", twin_mode="servo", reanchor="none", regimes=rest)


def _covers(model: NormativeModel, part: Sequence[float]) -> bool:
    """The part's residuals (here: their spread) within the model's."""
    return float(part[0]) ** 2 <= float(np.max(np.diag(model.sigma))) * 1.1


def test_a_log_unlike_the_others_needs_the_model_widened() -> None:
    spreads = (0.02, 0.02, 0.05)  # the third log flies what the other two never did
    logs = [_log(s, i) for i, s in enumerate(spreads)]
    checked = cross_check(["a", "b", "c"], logs, [[s] for s in spreads], make_model=_model, passes=_covers,
                          factors=(2.0, 4.0, 8.0))
    assert checked is not None
    # a and b are covered by a model with c in it; c needs (0.05 / ~0.02)^2 ~ 6x, so 8x
    assert checked.folds["a"] == checked.folds["b"] == 1.0 and checked.folds["c"] == 8.0
    assert checked.widened == 8.0
    # beyond every factor tried: said as None, not as the largest
    short = cross_check(["a", "b", "c"], logs, [[s] for s in spreads], make_model=_model, passes=_covers,
                        factors=(2.0,))
    assert short is not None and short.folds["c"] is None and short.widened is None
    # one log holds nothing out
    assert cross_check(["a"], logs[:1], [[0.02]], make_model=_model, passes=_covers, factors=(2.0,)) is None


def test_merged_sums_are_the_sums_of_all_samples() -> None:
    a, b = _log(0.02, 1), _log(0.05, 2)
    both = merged([a, b])[POOLED]
    assert both.n == 4000
    assert np.allclose(both.sum, a[POOLED].sum + b[POOLED].sum)
