"""Commissioning's check across logs: each nominal log held out of a model made from the others.

The held-out part of each log (its last 30%) flies the manoeuvres the rest of that log flew; a vehicle's next dive
may fly others. On ArduSub SITL's nominal dives the model checked on the same dives' held-out parts was widened 2x,
and still raised 5 false alarms in dives held out of it altogether (EVALUATION.md, "The rules on a real autopilot's
outputs"). Holding out whole logs in turn measures that: the widening each fold needs is said in the profile, so a
team knows how far its logs are from covering the next dive.
"""

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from aura.services.detector.detector import POOLED
from aura.services.detector.model import Accumulator, NormativeModel, widened


def accumulate(part: Iterable[tuple[Any, Any]], channels: Sequence[str], heading: str) -> dict[str, Accumulator]:
    """The residual sums of one log's (real, twin) pairs, pooled and per regime."""
    import numpy as np

    from aura.calibrate import residual_rows

    rows, regimes = residual_rows(iter(part), channels, heading=heading)
    out = {POOLED: Accumulator(len(channels))}
    out[POOLED].add(rows)
    labels = np.asarray(regimes)
    for regime in set(regimes) - {POOLED}:
        out.setdefault(regime, Accumulator(len(channels))).add(rows[labels == regime])
    return out


def merged(parts: Sequence[dict[str, Accumulator]]) -> dict[str, Accumulator]:
    out: dict[str, Accumulator] = {}
    for part in parts:
        for name, acc in part.items():
            out.setdefault(name, Accumulator(len(acc.sum))).merge(acc)
    return out


@dataclass(frozen=True)
class CrossCheck:
    widened: float | None  # the largest factor a fold needed; None when one needed more than any factor tried
    folds: dict[str, float | None]  # each held-out log's own


def cross_check(names: Sequence[str], sums: Sequence[dict[str, Accumulator]], pairs: Sequence[Sequence[Any]], *,
                make_model: Callable[[dict[str, Accumulator]], NormativeModel],
                passes: Callable[[NormativeModel, Sequence[Any]], bool], factors: Sequence[float]) -> CrossCheck | None:
    """For each log, the smallest widening (1, then `factors`) under which the model of the other logs `passes` on
    all of it; None with fewer than two logs."""
    if len(names) < 2:
        return None
    folds: dict[str, float | None] = {}
    for i, name in enumerate(names):
        base = make_model(merged([s for j, s in enumerate(sums) if j != i]))
        folds[name] = next((f for f in (1.0, *factors) if passes(base if f == 1.0 else widened(base, f), pairs[i])),
                           None)
    needed = [f for f in folds.values() if f is not None]
    return CrossCheck(max(needed) if len(needed) == len(folds) else None, folds)
