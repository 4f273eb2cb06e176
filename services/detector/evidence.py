"""Evidence-weighted persistence: the k-of-n debounce, and an event sooner when the window's evidence is overwhelming.

The k-of-n debounce asks k exceedances of a per-sample false-alarm probability p among the last n samples. Every
test compares its statistic with its threshold on the MD² scale (MD², z², the response's z²), and on that scale a
chi-squared statistic x on two degrees of freedom has the tail exp(-x/2): a sample at `ratio` times its threshold
has the p-value p^ratio exactly. A sample's evidence is ln(1/p-value) / ln(1/p), capped at k: for the residual test,
whose degrees of freedom vary, from its chi-squared tail; for the other tests, whose thresholds were set from
nominal running rather than from a distribution, the ratio (the two-degree tail). The window's evidence is their
sum, so that a sum of k is a product of p-values of p^k (Fisher's combination of the window's p-values): k
exceedances always reach it, so the rule is never later than the k-of-n, and a fault far past the threshold, or one
that climbed to it over the samples before, is raised on its second exceeding sample instead of its third.
`min_count` exceeding samples are still needed (2 by default), so that one sample, a telemetry glitch however large,
never raises an event.

Its rate under the model, with independent samples: the sum of n unit exponentials past k ln(1/p), at most about p^k
(k ln(1/p))^(n-1) / (n-1)! per window, 4e-19 at p = 1e-8, k = 3, n = 5, against C(n, k) p^k = 1e-23 for the k-of-n.
Both are far below what a real vehicle's misfit with the model gives, which is measured (EVALUATION.md).
"""

import math
from collections import deque
from collections.abc import Iterable

from aura.services.detector.debounce import Debouncer, Trigger


def evidence(ratios: Iterable[float | None], k: int) -> float:
    """A sample's evidence: the largest of its tests' statistic over threshold (both on the MD² scale), at most k."""
    best = max((r for r in ratios if r is not None and math.isfinite(r)), default=0.0)
    return min(float(k), max(0.0, best))


def chi2_evidence(md2: float, dof: int, p: float) -> float:
    """ln(1/p-value) / ln(1/p) of a chi-squared statistic: 1 at its threshold, about 0.04 at its mean."""
    from scipy.special import chdtrc  # as detector.chi2_sf: scipy.stats takes seconds to import

    tail = float(chdtrc(dof, md2))
    return math.inf if tail <= 0.0 else max(0.0, math.log(tail) / math.log(p))


class EvidenceDebouncer(Debouncer):
    """The k-of-n debounce that also raises when the window's evidence sums to k over `min_count` exceedances;
    re-arming is the k-of-n's."""

    def __init__(self, k: int, n: int, rearm_s: float, min_count: int = 2) -> None:
        super().__init__(k, n, rearm_s)
        if not 1 <= min_count <= k:
            raise ValueError("evidence needs 1 <= min_count <= k")
        self.min_count = min_count
        self._evidence: deque[tuple[float, bool, float]] = deque(maxlen=n)

    def update(self, t: float, exceed: bool, evidence: float | None = None) -> Trigger | None:
        """One sample's verdict and its evidence (without one, 1 for an exceedance and 0 otherwise: the k-of-n)."""
        if self.active:
            return super().update(t, exceed)
        e = (1.0 if exceed else 0.0) if evidence is None else min(float(self.k), max(0.0, evidence))
        if exceed:
            e = max(e, 1.0)  # an exceedance is one at least, whatever the caller's scale
        self._evidence.append((t, exceed, e))
        if not exceed:
            return None
        onsets = [ts for ts, ex, _ in self._evidence if ex]
        if len(onsets) >= self.k or (len(onsets) >= self.min_count and
                                     sum(ev for _, _, ev in self._evidence) >= self.k - 1e-9):
            self.active = True
            self._below_since = None
            self.clear()
            return Trigger(onsets[0], t)
        return None

    def clear(self) -> None:
        super().clear()
        self._evidence.clear()
