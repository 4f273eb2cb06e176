"""`aura calibrate-cases`: how much a past case should count (`reasoning.Weights`' case_weight and case_ramp),
measured on the anomalies `aura calibrate-cues` flies.

Each seed's anomalies, labelled with the fault injected as an operator would confirm it, are the memory the
other seed's anomalies are ranked against: all of them (a fleet's memory) and draws of a few (a handful of
primed sessions, where the nearest case is often of another cause). The three most similar are the retrieved
cases, as Agent A's query returns them. Every point of the grid is scored twice, averaged over the memories:
with the taxonomy as it is, and with each fault in turn taken out of it as a cause an operator taught (its
anomalies can then be named only from memory's cases). The scores: the log loss of the true label, top-1,
and the shares of anomalies whose leader is held CONFIDENT and right, or confident and wrong.

The cue weights were fitted on the same spread, so for the catalogued causes memory can add little here
but confidence; for the taught ones it is all there is. The point suggested has the lowest log loss over
both among those that name as many causes right and confidently as the present weights, on each (see
`suggest`). Nothing is written: the weights are `reasoning.Weights`' defaults.
"""

import math
import random
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Annotated, Any

import typer

MEMORY_SIZES: tuple[int | None, ...] = (None, 5, 15)  # None: every anomaly of the other seed
DRAWS = 20  # random memories of each smaller size
RETRIEVED = 3  # cases per query, as Agent A asks memory for them
CASE_WEIGHTS = (2.0, 3.0, 4.0, 5.0, 6.0)
RAMP_STARTS = (0.0, 0.6, 0.7, 0.75, 0.8, 0.85)
RAMP_ENDS = (0.9, 0.95, 1.0)


@dataclass(frozen=True)
class Score:
    """How well the rules backend ranked the queries with a memory: means over queries and memories."""

    log_loss: float
    top1: float
    confident_right: float
    confident_wrong: float


def memories(size: int, sizes: Sequence[int | None], draws: int, rng: random.Random) -> list[list[int]]:
    """Index sets into a memory of `size` cases: the whole of it for None, else `draws` random subsets."""
    out: list[list[int]] = []
    for n in sizes:
        if n is None or n >= size:
            out.append(list(range(size)))
        else:
            out.extend(rng.sample(range(size), n) for _ in range(draws))
    return out


def mean(scores: Sequence[Score]) -> Score:
    return Score(*(sum(getattr(s, f) for s in scores) / len(scores)
                   for f in ("log_loss", "top1", "confident_right", "confident_wrong")))


def taught(taxonomy: Any, label: str) -> Any:
    """The taxonomy as if `label` had never been catalogued, but an operator had taught it (no pattern, no checks)."""
    rest = taxonomy.__class__({k: f for k, f in taxonomy.faults.items() if k != label}, taxonomy.checks)
    return rest.with_label(label, "")


@dataclass(frozen=True)
class Trial:
    """Two seeds' labelled anomalies, each the other's memory."""

    sets: Mapping[int, Sequence[tuple[str, Any]]]
    similarity: Mapping[int, Sequence[Sequence[float]]]  # seed -> [query i][case j of the other seed]
    drawn: Mapping[int, Sequence[Sequence[int]]]  # seed -> the memories drawn from the other seed

    @classmethod
    def of(cls, sets: Mapping[int, Sequence[tuple[str, Any]]], rng: random.Random,
           sizes: Sequence[int | None] = MEMORY_SIZES, draws: int = DRAWS) -> "Trial":
        from aura.common.reasoning import similarity

        if len(sets) != 2:
            raise ValueError("a trial takes the anomalies of two seeds")
        (a, first), (b, second) = sets.items()
        return cls(sets, {a: [[similarity(q, c) for _, c in second] for _, q in first],
                          b: [[similarity(q, c) for _, c in first] for _, q in second]},
                   {a: memories(len(second), sizes, draws, rng), b: memories(len(first), sizes, draws, rng)})

    def score(self, taxonomy: Any, weights: Any, only: str | None = None) -> Score:
        """Each seed's anomalies (those of label `only`, if given) against the other's as memory, averaged over
        both directions and every memory."""
        return mean([self._direction(seed, taxonomy, weights, only) for seed in self.sets])

    def score_taught(self, taxonomy: Any, weights: Any) -> Score:
        """Each fault in turn as a cause the taxonomy lacks: its anomalies can be named only from memory's cases."""
        return mean([self.score(taught(taxonomy, label), weights, only=label) for label in taxonomy.faults])

    def _direction(self, seed: int, taxonomy: Any, weights: Any, only: str | None) -> Score:
        from aura.common import reasoning
        from aura.common.schemas import RetrievedCase

        memory = next(anomalies for s, anomalies in self.sets.items() if s != seed)
        similarity = self.similarity[seed]
        loss = top1 = right = wrong = 0.0
        count = 0
        for cases_at in self.drawn[seed]:
            for i, (truth, anomaly) in enumerate(self.sets[seed]):
                if only is not None and truth != only:
                    continue
                nearest = sorted(cases_at, key=lambda j: -similarity[i][j])[:RETRIEVED]
                cases = [RetrievedCase(case_id=str(j), label=memory[j][0], score=similarity[i][j]) for j in nearest]
                belief = reasoning.belief_of(reasoning.rank(anomaly, taxonomy, cases, weights=weights))
                leader = max(belief, key=lambda k: belief[k])
                confident = belief[leader] >= reasoning.CONFIDENT
                loss -= math.log(max(belief.get(truth, 0.0), 1e-9))
                top1 += leader == truth
                right += confident and leader == truth
                wrong += confident and leader != truth
                count += 1
        return Score(loss / count, top1 / count, right / count, wrong / count)


def _line(label: str, scores: Sequence[Score]) -> str:
    def cell(f: str) -> str:
        return " | ".join(f"{getattr(s, f):.3f}" if f == "log_loss" else f"{getattr(s, f):.0%}" for s in scores)

    return (f"{label:<22} log loss {cell('log_loss')}   top-1 {cell('top1')}   confident right "
            f"{cell('confident_right')}   confident wrong {cell('confident_wrong')}")


def calibrate_cases(
    seed: Annotated[int, typer.Option("--seed", min=0, help="Seed of one set of runs.")] = 11,
    check_seed: Annotated[int, typer.Option("--check-seed", min=0, help="Seed of the other set.")] = 12,
    jobs: Annotated[int, typer.Option("--jobs", "-j", min=1, help="Parallel processes.")] = 2,
) -> None:
    """Measure how much a past case should count, on the anomalies of `aura calibrate-cues`' spread."""
    from aura.calibrate_cues import simulate, spread_runs

    if seed == check_seed:
        raise typer.BadParameter("the two seeds must differ", param_hint="--check-seed")
    try:
        runs = {s: spread_runs(s) for s in (seed, check_seed)}
    except ValueError as exc:
        raise typer.BadParameter(str(exc), param_hint="--seed") from None
    report({s: simulate(r, jobs, f"seed {s}") for s, r in runs.items()}, random.Random(seed))


def report(sets: Mapping[int, Sequence[tuple[str, Any]]], rng: random.Random) -> None:
    """Score the present weights and the grid on two seeds' labelled anomalies, and name the best point."""
    import msgspec

    from aura.common import reasoning
    from aura.common.taxonomy import load_taxonomy

    trial = Trial.of(sets, rng)
    taxonomy = load_taxonomy()
    typer.echo(f"{sum(map(len, sets.values()))} anomalies; memories of "
               f"{', '.join('all' if n is None else str(n) for n in MEMORY_SIZES)} cases of the other seed; "
               "each point (case_weight, case_ramp): catalogued causes | causes taught | both")

    def both(weights: Any) -> tuple[Score, Score, Score]:
        known, learned = trial.score(taxonomy, weights), trial.score_taught(taxonomy, weights)
        return known, learned, mean([known, learned])

    present = reasoning.DEFAULT_WEIGHTS
    typer.echo(_line("no memory", both(msgspec.structs.replace(present, case_weight=0.0, min_case_score=1.1))))
    now = both(present)
    typer.echo(_line(f"present {present.case_weight:g}, {present.case_ramp[0]:g}-{present.case_ramp[1]:g}", now))
    grid: dict[tuple[float, float, float], tuple[Score, Score, Score]] = {}
    for weight in CASE_WEIGHTS:
        for start in RAMP_STARTS:
            for end in RAMP_ENDS:
                grid[weight, start, end] = both(msgspec.structs.replace(present, case_weight=weight,
                                                                        case_ramp=(start, end)))
                typer.echo(_line(f"{weight:g}, {start:g}-{end:g}", grid[weight, start, end]))
    best = suggest(grid, now)
    if best is None:
        typer.echo("no point keeps the present share of confident right leaders")
    else:
        typer.echo(f"suggested: case_weight {best[0]:g}, case_ramp ({best[1]:g}, {best[2]:g})")


def suggest(grid: Mapping[tuple[float, float, float], Sequence[Score]],
            present: Sequence[Score]) -> tuple[float, float, float] | None:
    """The point with the lowest log loss over both that names at least as many causes right and confidently, of
    the catalogued and of the taught, as the present weights: memory is for recognition, so fewer mistakes must
    not cost it."""
    keeping = [p for p, (known, learned, _) in grid.items()
               if known.confident_right >= present[0].confident_right - 1e-9
               and learned.confident_right >= present[1].confident_right - 1e-9]
    return min(keeping, key=lambda p: grid[p][2].log_loss, default=None)
