"""k-of-n persistence and re-arming, shared by the chi-squared detector and the baselines.

One noisy sample never triggers: an event needs k exceedances among the last n samples. Once raised,
the event holds until the statistic has stayed below its threshold for `rearm_s` of vehicle time, so
that one fault gives one event.
"""

from collections import deque
from dataclasses import dataclass


@dataclass(frozen=True)
class Trigger:
    onset_t: float  # the first exceeding sample among the k that triggered
    detected_t: float


class Debouncer:
    def __init__(self, k: int, n: int, rearm_s: float) -> None:
        if not 1 <= k <= n:
            raise ValueError("persistence needs 1 <= k <= n")
        self.k = k
        self.n = n
        self.rearm_s = rearm_s
        self._window: deque[tuple[float, bool]] = deque(maxlen=n)
        self._count = 0
        self.active = False  # an event is raised and not yet re-armed
        self._below_since: float | None = None

    def update(self, t: float, exceed: bool) -> Trigger | None:
        """One sample's verdict; returns a Trigger when an event starts."""
        if self.active:
            if exceed:
                self._below_since = None
            elif self._below_since is None:
                self._below_since = t
            elif t - self._below_since >= self.rearm_s:
                self.active = False
                self._below_since = None
                self.clear()
            return None
        window = self._window
        if len(window) == self.n and window[0][1]:
            self._count -= 1
        window.append((t, exceed))
        if exceed:
            self._count += 1
            if self._count >= self.k:
                onset = next(ts for ts, e in window if e)
                self.active = True
                self._below_since = None
                self.clear()
                return Trigger(onset, t)
        return None

    def clear(self) -> None:
        """Forget the samples in the window (a gate: an event never straddles one)."""
        self._window.clear()
        self._count = 0

    def end(self) -> None:
        """End a raised event at once (re-arm)."""
        self.active = False
        self._below_since = None
        self.clear()

    @property
    def rearmed_at(self) -> float | None:
        """While an event holds: since when the statistic has been below its threshold."""
        return self._below_since
