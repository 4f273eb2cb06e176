"""The process pool with a progress bar: results in order, in this process or in several."""

import os

from aura.common.pool import pool_map


def _square_and_pid(x: int) -> tuple[int, int]:
    return x * x, os.getpid()


def test_results_come_in_order_from_this_process_or_from_a_pool() -> None:
    inline = list(pool_map(_square_and_pid, list(range(5)), 1, "inline"))
    assert [r for r, _ in inline] == [0, 1, 4, 9, 16] and {p for _, p in inline} == {os.getpid()}
    pooled = list(pool_map(_square_and_pid, list(range(5)), 2, "pooled"))
    assert [r for r, _ in pooled] == [0, 1, 4, 9, 16] and os.getpid() not in {p for _, p in pooled}
