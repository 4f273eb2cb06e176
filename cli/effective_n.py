"""How many independent samples a regime's residuals are worth, and how wide that makes its honest covariance.

A commissioned model's covariance is an estimate from a few minutes of residuals at 10 Hz, and those residuals are
strongly autocorrelated: a twin whose sway damping is a little off shows one slowly varying ve error for a whole
strafe, so 50 s of strafes are a handful of independent values, not 500. `fit` uses the estimate as if it were
the spread, which a vehicle's next dive then exceeds. Here, per regime and channel:

- `autocorrelation_time`: the integrated autocorrelation time tau of the channel's residual within the regime's
  contiguous runs of samples (Sokal's window: the sum of the autocorrelations up to the first lag >= 5 tau);
- `variance_dof`: what the variance estimate is worth, n_eff, from the spread of its blocks 4 tau long (batch
  means of the squared deviations): far below the sample count where the samples are correlated, and lower still
  where a few blocks carry most of the variance (one manoeuvre seen briefly inside a regime of many);
- `variance_factor`: the channel's variance scaled to what n_eff cannot rule out: the upper one-sided `confidence`
  bound of a variance on n_eff - 1 degrees of freedom, (n_eff - 1) / chi2_{n_eff-1}(1 - c), times 1 + 1 / n_eff
  for the regime mean's own error (a new sample's predictive spread about an estimated mean).

At a few thousand effective samples the factor is 1.0x; at 20 it is 1.8x, at 5 4.6x (EVALUATION.md, "A
commissioned model honest about how much it saw").
"""

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from aura.services.detector.detector import POOLED

CONFIDENCE = 0.95  # the variance bound's one-sided confidence
SOKAL_WINDOW = 5.0  # the autocorrelations are summed up to the first lag at least this many tau
MAX_LAG = 600  # samples (60 s at 10 Hz): no longer correlation is estimated
BLOCK_TAUS = 4.0  # blocks this many tau long: adjacent ones nearly independent (batch means need blocks >> tau)


def runs(labels: Sequence[str], regime: str) -> list[slice]:
    """The contiguous runs of samples labelled `regime`."""
    out = []
    start = None
    for i, label in enumerate([*labels, None]):
        if label == regime and start is None:
            start = i
        elif label != regime and start is not None:
            out.append(slice(start, i))
            start = None
    return out


def autocorrelation_time(segments: Sequence[np.ndarray], *, max_lag: int = MAX_LAG) -> float:
    """The integrated autocorrelation time (in samples, >= 1) of one channel over `segments` (each a 1-d series of
    consecutive samples), about their common mean; pairs never span two segments. 1 when nothing varies."""
    parts = [np.asarray(s, dtype=float) for s in segments if len(s) > 0]
    if not parts:
        return 1.0
    mean = float(np.concatenate(parts).mean())
    centred = [p - mean for p in parts]
    gamma0 = sum(float(np.dot(c, c)) for c in centred) / sum(len(c) for c in centred)
    if not gamma0 > 0.0:
        return 1.0
    longest = max(len(c) for c in centred)
    tau = 1.0
    for lag in range(1, min(max_lag, longest - 1) + 1):
        pairs = sum(len(c) - lag for c in centred if len(c) > lag)
        if pairs == 0:
            break
        rho = sum(float(np.dot(c[:-lag], c[lag:])) for c in centred if len(c) > lag) / pairs / gamma0
        tau += 2.0 * rho
        if lag >= SOKAL_WINDOW * tau:
            break
    return max(1.0, tau)


def variance_dof(segments: Sequence[np.ndarray], tau: float) -> float:
    """The degrees of freedom a variance estimated from `segments` of one channel is worth: the segments cut into
    blocks `BLOCK_TAUS` tau long (nearly independent of each other), each block's sum of squared deviations about the
    common mean, and the dof of a chi-squared whose relative variance is the ratio estimator's from those blocks,
    2 (sum e)^2 / sum (e_j - s^2 n_j)^2. For independent Gaussian samples that is the sample count; where a few
    blocks (one manoeuvre's) carry most of the spread, it is about their number."""
    parts = [np.asarray(s, dtype=float) for s in segments if len(s) > 0]
    if not parts:
        return 0.0
    total = sum(len(p) for p in parts)
    mean = float(np.concatenate(parts).mean())
    size = max(1, round(BLOCK_TAUS * tau))
    energy, count = [], []
    for p in parts:
        for block in np.array_split(p - mean, max(1, round(len(p) / size))):
            energy.append(float(np.dot(block, block)))
            count.append(len(block))
    e, n = np.asarray(energy), np.asarray(count, dtype=float)
    s2 = e.sum() / n.sum()
    spread = float(np.sum((e - s2 * n) ** 2))
    if not spread > 0.0:
        return float(total)
    return float(min(total, 2.0 * e.sum() ** 2 / spread))


def variance_factor(n_eff: float, confidence: float = CONFIDENCE) -> float:
    """What a variance estimated from `n_eff` independent samples is scaled by to bound the spread from above."""
    from scipy.special import chdtri

    dof = max(1.0, n_eff - 1.0)
    return float(dof / chdtri(dof, confidence) * (1.0 + 1.0 / max(1.0, n_eff)))


@dataclass(frozen=True)
class Effective:
    """Per regime (and POOLED), each channel's sample count, autocorrelation time and effective count."""

    channels: tuple[str, ...]
    samples: dict[str, int]
    tau: dict[str, np.ndarray]
    n_eff: dict[str, np.ndarray]
    spread: dict[str, np.ndarray] = field(default_factory=dict)  # each channel's mean square about the pooled mean

    def factors(self, confidence: float = CONFIDENCE) -> dict[str, np.ndarray]:
        return {r: np.array([variance_factor(float(n), confidence) for n in v]) for r, v in self.n_eff.items()}

    def thinnest(self) -> dict[str, tuple[str, float]]:
        """Per regime, the channel with the fewest effective samples, and how many."""
        return {r: (self.channels[int(np.argmin(v))], float(np.min(v))) for r, v in self.n_eff.items()}


def effective(logs: Sequence[tuple[np.ndarray, Sequence[str]]], channels: Sequence[str]) -> Effective:
    """From each log's residual rows (samples x channels, complete rows in time order) and their regimes' labels:
    per regime and channel the effective count, summed over the logs (logs are independent of each other)."""
    dim = len(channels)
    samples: dict[str, int] = {}
    tau: dict[str, np.ndarray] = {}
    n_eff: dict[str, np.ndarray] = {}
    spread: dict[str, np.ndarray] = {}
    valid = [rows[np.isfinite(rows).all(axis=1)] for rows, _ in logs if len(rows)]
    centre = np.concatenate(valid).mean(axis=0) if valid and sum(len(v) for v in valid) else np.zeros(dim)
    names = [*sorted({label for _, labels in logs for label in labels} - {POOLED}), POOLED]
    marked = []  # each log's rows and labels, a row with a non-finite value unlabelled
    for rows, labels in logs:
        keep = np.isfinite(rows).all(axis=1) if len(rows) else np.zeros(0, dtype=bool)
        marked.append((rows, [lab if ok else "" for lab, ok in zip(labels, keep, strict=True)]))
    for regime in names:
        segments: list[np.ndarray] = []  # (run length, dim) blocks over every log
        for rows, marks in marked:
            pooled = [POOLED if m else "" for m in marks] if regime == POOLED else marks
            segments += [rows[s] for s in runs(pooled, regime)]
        if not segments:
            continue
        taus = np.array([autocorrelation_time([s[:, i] for s in segments]) for i in range(dim)])
        samples[regime] = sum(len(s) for s in segments)
        tau[regime] = taus
        n_eff[regime] = np.array([variance_dof([s[:, i] for s in segments], t) for i, t in enumerate(taus)])
        spread[regime] = np.mean(np.square(np.vstack(segments) - centre), axis=0)
    return Effective(tuple(channels), samples, tau, n_eff, spread)


def residual_logs(parts: Sequence[Iterable[tuple[Any, Any]]], channels: Sequence[str],
                  heading: str) -> list[tuple[np.ndarray, list[str]]]:
    """Each log part's residual rows and regimes, as the model's sums are made from them (calibrate.residual_rows)."""
    from aura.calibrate import residual_rows

    return [residual_rows(iter(part), channels, heading=heading) for part in parts]


def honest_factors(eff: Effective, floor: Mapping[str, float], regimes: Iterable[str],
                   confidence: float = CONFIDENCE) -> dict[str, np.ndarray]:
    """Per regime (and POOLED) each channel's variance factor: the larger of what its effective count asks and
    `floor`'s factor for the regime (the held-out widening or fold floor; a regime without one the pooled one).
    A regime the effective counts lack (it had too few samples to be counted) takes the pooled channels' factors."""
    by = eff.factors(confidence)
    dim = len(eff.channels)
    pooled_floor = floor.get(POOLED, 1.0)
    pooled = np.maximum(by.get(POOLED, np.ones(dim)), pooled_floor)
    out = {POOLED: pooled}
    for r in regimes:
        own = by.get(r, by.get(POOLED, np.ones(dim)))
        out[r] = np.maximum(own, floor.get(r, pooled_floor))
    return out


def report(eff: Effective, factors: Mapping[str, np.ndarray], floor: Mapping[str, float]) -> list[str]:
    """What `aura commission` says: per regime of the model (those with `factors`), what its samples were worth on
    its thinnest channel, and the channels the bound widened beyond the held-out widening's (or fold floor's)."""
    pooled_floor = floor.get(POOLED, 1.0)
    out = [f"  the residuals are autocorrelated: each regime's channels at least as wide as the {CONFIDENCE:.0%} "
           "upper bound of their variance on the samples they are worth"]
    for regime in sorted(set(eff.n_eff) & set(factors), key=lambda r: (r == POOLED, r)):
        channel, n = eff.thinnest()[regime]
        i = eff.channels.index(channel)
        raised = [f"{c} {f:.3g}x" for c, f in zip(eff.channels, factors.get(regime, ()), strict=False)
                  if f > floor.get(regime, pooled_floor) * (1.0 + 1e-9)]
        out.append(f"    {regime}: {eff.samples[regime]} samples, {channel} worth {n:.0f} "
                   f"(tau {eff.tau[regime][i]:.1f})" + (f"; widened {', '.join(raised)}" if raised else ""))
    return out


def correlation_shrinkage(n_eff: float, dim: int) -> float:
    """How far a regime's correlations are pulled toward none: dim / (dim + n_eff), as if `dim` samples of
    uncorrelated channels were added. From few effective samples a correlation matrix's small eigenvalues come out
    far too small (Marchenko-Pastur: by (1 - sqrt(dim / n))^2), and the MD^2 of a new sample along them far too
    large; at a thousand it is the 0.01 `fit` shrinks by anyway."""
    return dim / (dim + max(1.0, n_eff))


def shrunk(model: Any, eff: Effective) -> Any:
    """`model` with each regime's (and the pooled) correlations shrunk by `correlation_shrinkage` of the regime's
    thinnest channel's effective count, the variances kept; a regime without counts takes the pooled ones."""
    import msgspec

    dim = len(model.channels)

    def one(cov: Any, regime: str) -> list[list[float]]:
        counts = eff.n_eff.get(regime, eff.n_eff.get(POOLED))
        lam = correlation_shrinkage(float(np.min(counts)) if counts is not None else 1.0, dim)
        c = np.asarray(cov)
        std = np.sqrt(np.diag(c))
        corr = c / np.outer(std, std)
        corr = (1.0 - lam) * corr + lam * np.eye(dim)
        out = corr * np.outer(std, std)
        return ((out + out.T) / 2.0).tolist()  # type: ignore[no-any-return]

    regimes = {r: msgspec.structs.replace(rs, covariance=one(rs.covariance, r)) for r, rs in model.regimes.items()}
    return msgspec.structs.replace(model, covariance=one(model.covariance, POOLED), regimes=regimes)


def thin_regimes(model: Any, eff: Effective, confidence: float = CONFIDENCE) -> Any:
    """`model` with an entry for each regime the logs flew too little of for statistics of its own (the detector
    would judge its samples by the pooled ones): the pooled mean and covariance, each channel's variance raised to
    the upper bound of the regime's own spread about that mean on the samples it is worth, where that is wider.
    A regime whose few samples were as quiet as the pooled ones is left to the pooled statistics."""
    import msgspec

    from aura.services.detector.model import RegimeStats
    from aura.services.detector.regimes import regime_names

    known = set(regime_names(model.phase_edges))
    pooled = np.asarray(model.covariance)
    regimes = dict(model.regimes)
    for r in sorted(set(eff.spread) - set(model.regimes) - {POOLED}):
        if r not in known:
            continue
        bound = eff.spread[r] * np.array([variance_factor(float(n), confidence) for n in eff.n_eff[r]])
        ratio = np.maximum(1.0, bound / np.diag(pooled))
        if not np.any(ratio > 1.0):
            continue
        s = np.sqrt(ratio)
        cov = pooled * np.outer(s, s)
        regimes[r] = RegimeStats(mean=list(model.mean), covariance=((cov + cov.T) / 2.0).tolist(),
                                 samples=eff.samples[r])
    return msgspec.structs.replace(model, regimes=regimes)
