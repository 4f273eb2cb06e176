"""Trying again: a wait that grows from try to try (`Backoff`), and when each of several things is due again
(`Retries`). Used by `aura up` to restart a crashed service, by Agent B to resend an unacknowledged
diagnosis, and by the operator client to resend an unanswered reply. Times are the caller's clock."""

import math
from collections.abc import Hashable
from dataclasses import dataclass, field
from typing import Generic, TypeVar

K = TypeVar("K", bound=Hashable)


@dataclass(frozen=True)
class Backoff:
    """The wait before try n + 1 after n failed ones: `initial`, times `factor` each further try, at most
    `maximum` (`factor=1`: a fixed interval)."""

    initial: float
    factor: float = 2.0
    maximum: float = math.inf

    def wait(self, failures: int) -> float:
        """The wait after ``failures`` consecutive failed tries (none after none)."""
        if failures < 1:
            return 0.0
        return min(self.maximum, self.initial * self.factor ** (failures - 1))


@dataclass
class Retries(Generic[K]):
    """When each pending thing is due again: `add` it, take what `due(now)` gives (each then waits its next
    backoff), and `done` it when it needs no more tries."""

    backoff: Backoff
    _next: dict[K, float] = field(default_factory=dict)
    _tries: dict[K, int] = field(default_factory=dict)

    def add(self, key: K, now: float, first_at: float | None = None) -> None:
        """Pending from ``now``: due at once, or at ``first_at``."""
        self._next[key] = now if first_at is None else first_at
        self._tries[key] = 0

    def due(self, now: float) -> list[K]:
        ready = [k for k, at in self._next.items() if at <= now]
        for key in ready:
            self._tries[key] += 1
            self._next[key] = now + self.backoff.wait(self._tries[key])
        return ready

    def done(self, key: K) -> None:
        self._next.pop(key, None)
        self._tries.pop(key, None)

    def __contains__(self, key: object) -> bool:
        return key in self._next

    def __len__(self) -> int:
        return len(self._next)
