"""A map over processes with a progress bar: how the calibrations and benches run their independent jobs."""

from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import TypeVar

J = TypeVar("J")
R = TypeVar("R")


def pool_map(fn: Callable[[J], R], jobs: Sequence[J], workers: int, label: str) -> Iterator[R]:
    """``fn`` of each job, in order, in a pool of ``workers`` processes (in this one when ``workers <= 1``),
    with a transient progress bar labelled ``label`` advanced as each result comes."""
    from rich.progress import Progress  # rich only once a bar is drawn

    with Progress(transient=True) as progress:
        task = progress.add_task(label, total=len(jobs))
        if workers <= 1:
            results: Iterable[R] = map(fn, jobs)
            for r in results:
                yield r
                progress.advance(task)
            return
        with ProcessPoolExecutor(max_workers=workers) as pool:
            for r in pool.map(fn, jobs, chunksize=1):
                yield r
                progress.advance(task)
