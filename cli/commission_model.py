"""How far a detector model made from a few minutes of one vehicle's logs may be trusted, per regime.

A commissioned model is made from each regime's own residuals, a few hundred to a few thousand samples at 10 Hz
(strongly correlated ones), and its covariance is tighter than the spread of the next dive's: on simulated
vehicles commissioned on 2 min per pilot profile it raised 7.7 false alarms per hour where the shipped model,
made over many vehicles, raised 2.4 (EVALUATION.md, "The detector on commissioned simulated vehicles"). Two
corrections, each pure and each measured in EVALUATION.md ("Commissioned models that know how little they saw"):

- `toward_prior`: each regime's covariance shrunk toward a prior model's (the shipped one for the same drive) in
  proportion to how little data it had, Σ = (n S + k P) / (n + k); a regime the logs did not hold takes the
  prior's covariance instead of falling back to the logs' pooled one.
- `fold_inflation` / `inflated`: a floor from the check across logs: each log's residuals against the model of
  the others, per regime, the mean MD² over the channels' count; where held-out logs show more spread than the
  model claims, the regime's covariance is scaled up by that ratio (never down).
- `regime_widening`: the held-out check widening only the regimes (and, with `per_channel`, the channels) whose
  held-out samples raised an event, instead of every regime by one factor: at 10 min per profile the uniform
  factor (2-4x) blunted every channel of every regime for the tails of a few.
"""

from collections import Counter, deque
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import msgspec
import numpy as np

from aura.services.detector.detector import POOLED
from aura.services.detector.model import Accumulator, NormativeModel, RegimeStats, widened


@dataclass(frozen=True)
class ModelPolicy:
    """How commissioning turns the logs' residual sums into the profile's model (the defaults: as made)."""

    prior_samples: float = 0.0  # k: the prior's weight, in samples, against each regime's own
    prior_narrows: bool = False  # whether the prior may narrow a channel (else it is a floor)
    fold_floor: bool = False  # scale each regime up to what the logs held out of it show
    # ... after the held-out widening, each regime at the larger of the two, so never narrower than that widening
    fold_after_widening: bool = False
    across: bool = False  # widen at least as much as the check across logs asked (cli/crosscheck.py)
    exceed_share: float | None = None  # the held-out part's share over the threshold that widens (None: commission's)
    # widen only the regimes whose held-out samples raised an event (or passed too often), each by its own step
    per_regime: bool = False
    per_channel: bool = False  # ... and in them only the channels that carried those samples' MD²
    margin: float = 1.0  # what asked for widening gets this much more than the held-out part asked
    # each regime's channels at least as wide as their effective sample counts allow (aura.effective_n)
    effective: bool = False
    correlations: bool = False  # ... and their correlations shrunk as far as those counts ask
    thin: bool = False  # ... and regimes too thin for statistics of their own get the pooled ones, bounded by theirs

    @property
    def name(self) -> str:
        parts = [f"prior {self.prior_samples:g}" + (" (may narrow)" if self.prior_narrows else "")
                 ] if self.prior_samples > 0 else []
        parts += [("fold floor over the widening" if self.fold_after_widening else "fold floor")
                  ] if self.fold_floor else []
        parts += ["across logs"] if self.across else []
        parts += [f"held-out share {self.exceed_share:g}"] if self.exceed_share is not None else []
        parts += [("widened per regime and channel" if self.per_channel else "widened per regime")
                  + (f" x{self.margin:g}" if self.margin != 1.0 else "")] if self.per_regime else []
        parts += ["bounded by the effective samples" + (", correlations shrunk" if self.correlations else "")
                  + (", thin regimes bounded" if self.thin else "")] if self.effective else []
        return ", ".join(parts) or "as made"


def _stats(model: NormativeModel, regime: str) -> tuple[np.ndarray, np.ndarray]:
    rs = model.regimes.get(regime)
    if rs is None:
        return model.mu, model.sigma
    return np.asarray(rs.mean), np.asarray(rs.covariance)


def unwidened(model: NormativeModel) -> NormativeModel:
    """The model as made, before `services.detector.model.widened` scaled it (that names its factor in the
    provenance's command, as `--widen F`): the shipped servo-drive model is 25x widened to stay quiet on a vehicle
    it has never seen, which is no measure of one vehicle's spread."""
    words = model.provenance.command.split()
    factor = 1.0
    for i, word in enumerate(words[:-1]):
        if word == "--widen":
            factor *= float(words[i + 1])
    return model if factor == 1.0 else widened(model, 1.0 / factor)


def toward_prior(model: NormativeModel, prior: NormativeModel, pseudo_samples: float, *,
                 narrows: bool = False) -> NormativeModel:
    """`model` with each covariance pulled toward `prior`'s for the same regime (its pooled one where it has
    none) as if the prior were `pseudo_samples` samples more; regimes `prior` has and `model` lacks are added with
    the prior's covariance about `model`'s pooled mean. Means stay the model's own: a fitted twin's bias is not
    the shipped twin's. Unless `narrows`, no channel's spread ends below the model's own: the prior is a floor
    (pulled plainly, the yaw profile's false alarms doubled on development vehicles where the prior's yaw rate
    was the tighter)."""
    if list(prior.channels) != list(model.channels):
        raise ValueError(f"the prior model's channels {prior.channels} are not the model's {model.channels}")
    if pseudo_samples < 0:
        raise ValueError("the prior's weight is a number of samples, >= 0")
    if pseudo_samples == 0:
        return model

    def pulled(cov: np.ndarray, n: int, target: np.ndarray) -> list[list[float]]:
        out = (n * cov + pseudo_samples * target) / (n + pseudo_samples)
        if not narrows:
            scale = np.sqrt(np.maximum(1.0, np.diag(cov) / np.diag(out)))
            out = out * np.outer(scale, scale)
        return ((out + out.T) / 2.0).tolist()  # type: ignore[no-any-return]

    regimes: dict[str, RegimeStats] = {}
    for name in sorted(set(model.regimes) | set(prior.regimes)):
        own = model.regimes.get(name)
        target = _stats(prior, name)[1]
        if own is None:
            regimes[name] = RegimeStats(mean=list(model.mean), covariance=target.tolist(), samples=0)
        else:
            regimes[name] = msgspec.structs.replace(own, covariance=pulled(np.asarray(own.covariance), own.samples,
                                                                            target))
    return msgspec.structs.replace(model, covariance=pulled(model.sigma, model.provenance.samples, prior.sigma),
                                   regimes=regimes)


def mean_md2(acc: Accumulator, mu: np.ndarray, sigma: np.ndarray) -> float:
    """The mean Mahalanobis distance² of the accumulated residuals about (mu, sigma), from their sums alone."""
    if acc.n == 0:
        raise ValueError("no samples")
    m = acc.sum / acc.n
    second = acc.outer / acc.n - np.outer(m, mu) - np.outer(mu, m) + np.outer(mu, mu)
    return float(np.trace(np.linalg.solve(sigma, second)))


def fold_inflation(per_log: Sequence[Mapping[str, Accumulator]],
                   make_model: Callable[[dict[str, Accumulator]], NormativeModel]) -> dict[str, float]:
    """Per regime (and pooled), the mean MD² per channel of each log's residuals against a model of the other
    logs, pooled over the logs: 1 where held-out logs are as spread as the model says, more where they are not.
    Empty with fewer than two logs."""
    if len(per_log) < 2:
        return {}
    total: dict[str, float] = {}
    count: dict[str, int] = {}
    for i, held in enumerate(per_log):
        others: dict[str, Accumulator] = {}
        for j, part in enumerate(per_log):
            if j != i:
                for name, acc in part.items():
                    others.setdefault(name, Accumulator(len(acc.sum))).merge(acc)
        if POOLED not in others or others[POOLED].n < 2:
            continue
        model = make_model(others)
        dim = len(model.channels)
        for name, acc in held.items():
            if acc.n == 0:
                continue
            mu, sigma = _stats(model, name) if name != POOLED else (model.mu, model.sigma)
            total[name] = total.get(name, 0.0) + mean_md2(acc, mu, sigma) * acc.n / dim
            count[name] = count.get(name, 0) + acc.n
    return {name: total[name] / count[name] for name in total}


def inflated(model: NormativeModel, ratios: Mapping[str, float]) -> NormativeModel:
    """Each covariance scaled by its regime's ratio where that is above 1 (the pooled one by the pooled ratio; a
    regime without one by the pooled ratio too)."""
    pooled = max(1.0, ratios.get(POOLED, 1.0))
    regimes = {name: msgspec.structs.replace(rs, covariance=(np.asarray(rs.covariance)
                                                             * max(1.0, ratios.get(name, pooled))).tolist())
               for name, rs in model.regimes.items()}
    return msgspec.structs.replace(model, covariance=(model.sigma * pooled).tolist(), regimes=regimes)


def at_least(ratios: Mapping[str, float], factor: float, regimes: Iterable[str]) -> dict[str, float]:
    """Each regime's (and the pooled) ratio, no less than `factor`; a regime without one takes the pooled ratio."""
    pooled = ratios.get(POOLED, 1.0)
    return {POOLED: max(factor, pooled), **{r: max(factor, ratios.get(r, pooled)) for r in regimes}}


def apply(policy: ModelPolicy, model: NormativeModel, *, prior: NormativeModel | None,
          ratios: Mapping[str, float]) -> NormativeModel:
    """The profile's model under `policy`: the fold floor first (it measures the logs' own model), then the prior."""
    out = inflated(model, ratios) if policy.fold_floor else model
    if policy.prior_samples > 0:
        if prior is None:
            raise ValueError("a prior weight was given without a prior model")
        out = toward_prior(out, unwidened(prior), policy.prior_samples, narrows=policy.prior_narrows)
    return out


def scaled(model: NormativeModel, factors: Mapping[str, np.ndarray]) -> NormativeModel:
    """Each named regime's covariance (POOLED: the pooled one) with channel i's variance times factors[regime][i],
    its correlations kept; regimes not named as made."""
    def one(cov: Any, v: np.ndarray) -> list[list[float]]:
        s = np.sqrt(np.asarray(v, dtype=float))
        return (np.asarray(cov) * np.outer(s, s)).tolist()  # type: ignore[no-any-return]

    regimes = {name: msgspec.structs.replace(rs, covariance=one(rs.covariance, factors[name])) if name in factors
               else rs for name, rs in model.regimes.items()}
    covariance = one(model.sigma, factors[POOLED]) if POOLED in factors else model.covariance
    return msgspec.structs.replace(model, covariance=covariance, regimes=regimes)


@dataclass
class HeldOut:
    """A detector on the held-out part, per regime: samples, those over the threshold, the events each raised
    (an event's regimes are those of its samples over the MD² threshold; "" when none was, another test's),
    and each channel's summed share of MD² over the regime's samples past the threshold."""

    samples: Counter[str] = field(default_factory=Counter)
    exceed: Counter[str] = field(default_factory=Counter)
    events: Counter[str] = field(default_factory=Counter)
    shares: dict[str, np.ndarray] = field(default_factory=dict)
    raised: int = 0

    def quiet(self, share: float) -> bool:
        return self.raised == 0 and sum(self.exceed.values()) <= share * sum(self.samples.values())

    def asking(self, share: float) -> set[str]:
        """The regimes a wider model would quiet: those that raised an event, and, if the part passes the
        threshold too often as a whole, those that do so themselves."""
        out = {r for r in self.events if r}
        if sum(self.exceed.values()) > share * sum(self.samples.values()):
            out |= {r for r, n in self.exceed.items() if n > share * self.samples[r]}
        return out


def held_out(model: NormativeModel, parts: Sequence[Sequence[tuple[Any, Any]]],
             detector: Callable[[NormativeModel], Any]) -> HeldOut:
    out = HeldOut()
    dim = len(model.channels)
    for part in parts:
        det = detector(model)
        recent: deque[tuple[float, str]] = deque(maxlen=50)
        for real, twin in part:
            result = det.step(real, twin)
            if result.md2 is not None:
                regime = det.regime
                out.samples[regime] += 1
                if result.threshold is not None and result.md2 > result.threshold:
                    out.exceed[regime] += 1
                    recent.append((result.t, regime))
                    got = det.contributions(result.residual, regime)
                    acc = out.shares.setdefault(regime, np.zeros(dim))
                    for i, c in enumerate(model.channels):
                        acc[i] += got.get(c, 0.0)
            if result.anomaly is not None:
                out.raised += 1
                a = result.anomaly
                regimes = {r for t, r in recent if a.onset_t - 0.1 <= t <= a.detected_t}
                out.events.update(regimes or {""})
    return out


def _next(value: float, steps: Sequence[float]) -> float:
    return next((s for s in steps if s > value * (1.0 + 1e-9)), steps[-1])


def regime_widening(model: NormativeModel, parts: Sequence[Sequence[tuple[Any, Any]]],
                    detector: Callable[[NormativeModel], Any], *, steps: Sequence[float], share: float,
                    start: Mapping[str, float] | None = None, per_channel: bool = False, margin: float = 1.0,
                    rounds: int = 24) -> tuple[NormativeModel, dict[str, np.ndarray], HeldOut]:
    """`model` widened on the held-out `parts` only where they ask: each regime that raised an event (or passed
    the threshold too often) steps to the next of `steps` (the variance factor), all its channels or, with
    `per_channel`, those that carried at least half the largest channel's share of its MD² over the threshold;
    until the held-out part is quiet, nothing asks that can still widen, or `rounds`. `start`: each regime's
    factor to begin at (the fold floor; a regime without one the pooled one). What asked ends `margin` times
    wider. Returns the model, each regime's channel factors and the last check."""
    dim = len(model.channels)
    begin = dict(start or {})
    pooled = max(1.0, begin.get(POOLED, 1.0))
    factors = {r: np.full(dim, max(1.0, begin.get(r, pooled)) if r != POOLED else pooled)
               for r in [POOLED, *model.regimes]}
    asked: dict[str, np.ndarray] = {}
    got = held_out(scaled(model, factors), parts, detector)
    for _ in range(rounds):
        if got.quiet(share):
            break
        moved = False
        for r in sorted(got.asking(share) & set(factors)):
            v = factors[r]
            if per_channel:
                s = got.shares.get(r, np.zeros(dim)) * (v < steps[-1])
                which = s >= 0.5 * s.max() if s.max() > 0 else v < steps[-1]
            else:
                which = np.full(dim, v.max() < steps[-1])
            if which.any():
                v[which] = [_next(x, steps) for x in v[which]] if per_channel else _next(float(v.max()), steps)
                asked[r] = asked.get(r, np.zeros(dim, dtype=bool)) | which
                moved = True
        if not moved:
            break
        got = held_out(scaled(model, factors), parts, detector)
    if margin != 1.0 and asked:
        for r, which in asked.items():
            factors[r][which] *= margin
        got = held_out(scaled(model, factors), parts, detector)
    return scaled(model, factors), factors, got
