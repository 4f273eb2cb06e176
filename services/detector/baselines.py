"""Baselines on the same residuals as the chi-squared detector, with the same persistence and re-arming.

- fixed per-channel threshold: an alarm when any channel's standardised residual |r_i - mu_i| / sigma_i
  exceeds h;
- CUSUM: two-sided cumulative sums per standardised channel, S+ = max(0, S+ + z - kappa) and
  S- = max(0, S- - z - kappa), an alarm when the largest exceeds h.

Each threshold h is tuned (:func:`tune`) on nominal residuals so that its per-sample alarm fraction is
the chi-squared detector's on the same data: the comparison is then at the same false-alarm rate.
"""

import math

import numpy as np

from aura.services.detector.debounce import Debouncer, Trigger


class Baseline:
    name = "baseline"

    def __init__(self, mu: np.ndarray, sigma: np.ndarray, *, threshold: float, k: int, n: int, rearm_s: float) -> None:
        self.mu = np.asarray(mu, dtype=float)
        self.std = np.sqrt(np.diag(np.asarray(sigma, dtype=float)))
        self.threshold = threshold
        self.debounce = Debouncer(k, n, rearm_s)

    def statistic(self, r: np.ndarray) -> float:
        raise NotImplementedError

    def update(self, t: float, r: np.ndarray | None) -> Trigger | None:
        """One residual (None: gated, which clears the window as it does for the detector)."""
        if r is None:
            self.gate()
            return None
        x = self.statistic(r)
        if math.isnan(x):
            return None
        return self.debounce.update(t, x > self.threshold)

    def gate(self) -> None:
        self.debounce.clear()


class FixedThreshold(Baseline):
    name = "fixed_threshold"

    def statistic(self, r: np.ndarray) -> float:
        z = np.abs(r - self.mu) / self.std
        z = z[~np.isnan(z)]
        return float(z.max()) if len(z) else math.nan


class Cusum(Baseline):
    name = "cusum"

    def __init__(self, mu: np.ndarray, sigma: np.ndarray, *, threshold: float, k: int, n: int, rearm_s: float,
                 kappa: float = 0.5) -> None:
        super().__init__(mu, sigma, threshold=threshold, k=k, n=n, rearm_s=rearm_s)
        self.kappa = kappa
        self.pos = np.zeros(len(self.mu))
        self.neg = np.zeros(len(self.mu))

    def statistic(self, r: np.ndarray) -> float:
        z = (r - self.mu) / self.std
        z = np.nan_to_num(z, nan=0.0)  # a missing channel adds no evidence either way
        self.pos = np.maximum(0.0, self.pos + z - self.kappa)
        self.neg = np.maximum(0.0, self.neg - z - self.kappa)
        return float(max(self.pos.max(), self.neg.max()))

    def gate(self) -> None:
        super().gate()
        self.pos[:] = 0.0
        self.neg[:] = 0.0


def statistics(kind: str, mu: np.ndarray, sigma: np.ndarray, runs: list[np.ndarray], kappa: float = 0.5) -> np.ndarray:
    """The baseline's statistic over nominal residual runs (rows of one run are consecutive samples)."""
    out: list[float] = []
    for run in runs:
        if kind == "fixed_threshold":
            b: Baseline = FixedThreshold(mu, sigma, threshold=math.inf, k=1, n=1, rearm_s=0.0)
        else:
            b = Cusum(mu, sigma, threshold=math.inf, k=1, n=1, rearm_s=0.0, kappa=kappa)
        out.extend(b.statistic(r) for r in run)
    values = np.asarray(out)
    kept: np.ndarray = values[~np.isnan(values)]
    return kept


def tune(values: np.ndarray, alarm_fraction: float) -> float:
    """The threshold whose exceedance fraction over `values` is `alarm_fraction` (at most)."""
    if len(values) == 0:
        raise ValueError("no nominal residuals to tune a baseline on")
    q = min(max(1.0 - alarm_fraction, 0.0), 1.0)
    return float(np.quantile(values, q, method="higher"))
