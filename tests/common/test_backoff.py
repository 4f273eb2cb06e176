"""Backoff and the retry schedule that `aura up`, Agent B's resends and the operator client share."""

from aura.common.backoff import Backoff, Retries


def test_the_wait_grows_by_its_factor_up_to_its_maximum() -> None:
    assert [Backoff(0.5, 2.0, 3.0).wait(n) for n in range(6)] == [0.0, 0.5, 1.0, 2.0, 3.0, 3.0]
    assert [Backoff(2.0, factor=1.0).wait(n) for n in range(1, 4)] == [2.0, 2.0, 2.0]


def test_each_pending_thing_is_due_on_its_own_schedule_until_done() -> None:
    r: Retries[str] = Retries(Backoff(1.0, 2.0, 4.0))
    r.add("a", now=0.0)
    r.add("b", now=0.0, first_at=2.0)
    due = {t: r.due(t) for t in (x * 0.5 for x in range(16))}
    assert [t for t, keys in due.items() if "a" in keys] == [0.0, 1.0, 3.0, 7.0]
    assert [t for t, keys in due.items() if "b" in keys] == [2.0, 3.0, 5.0]
    assert len(r) == 2
    r.done("a")
    assert "a" not in r and "b" in r and r.due(100.0) == ["b"]
