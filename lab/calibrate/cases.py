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

`--cases EXPORT` scores the cases a memory holds instead (`aura memory export`: a fleet's confirmed faults
from real dives), each ranked against the others. Those are what can say how much a case should count where
the patterns are not the whole story.
"""

import math
import random
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

if TYPE_CHECKING:
    from aura.common.schemas import RetrievedCase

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


Labelled = Sequence[tuple[str, Any]]  # (the confirmed label, its anomaly)


@dataclass(frozen=True)
class Direction:
    """Queries ranked against a memory: for each memory drawn from it, the cases each query retrieves (they
    depend on the similarity alone, so every point of the grid ranks the same retrievals)."""

    queries: Labelled
    retrieved: "Sequence[Sequence[Sequence[RetrievedCase]]]"  # [memory drawn][query i] -> its nearest cases

    def score(self, taxonomy: Any, weights: Any, only: str | None = None) -> Score | None:
        """The mean over the queries (those of label `only`, if given) and the memories; None if none is asked."""
        from aura import reasoning

        loss = top1 = right = wrong = 0.0
        count = 0
        for retrieved in self.retrieved:
            for (truth, anomaly), cases in zip(self.queries, retrieved, strict=True):
                if only is not None and truth != only:
                    continue
                belief = reasoning.belief_of(reasoning.rank(anomaly, taxonomy, cases, weights=weights))
                leader = max(belief, key=lambda k: belief[k])
                confident = belief[leader] >= reasoning.CONFIDENT
                loss -= math.log(max(belief.get(truth, 0.0), 1e-9))
                top1 += leader == truth
                right += confident and leader == truth
                wrong += confident and leader != truth
                count += 1
        return Score(loss / count, top1 / count, right / count, wrong / count) if count else None


def _direction(queries: Labelled, memory: Labelled, rng: random.Random, sizes: Sequence[int | None], *, draws: int,
               itself: bool = False) -> Direction:
    """The queries against memories drawn from `memory`; when `itself`, the queries are the memory, and a query
    never retrieves its own case."""
    from aura.common.schemas import RetrievedCase
    from aura.reasoning import similarity

    alike = [[similarity(q, c) for _, c in memory] for _, q in queries]

    def nearest(i: int, cases_at: Sequence[int]) -> list[RetrievedCase]:
        held = sorted((j for j in cases_at if not (itself and j == i)), key=lambda j: -alike[i][j])
        return [RetrievedCase(case_id=str(j), label=memory[j][0], score=alike[i][j]) for j in held[:RETRIEVED]]

    return Direction(queries, [[nearest(i, cases_at) for i in range(len(queries))]
                               for cases_at in memories(len(memory), sizes, draws, rng)])


@dataclass(frozen=True)
class Trial:
    """Labelled anomalies ranked against memories of labelled anomalies, one or more ways round."""

    directions: Sequence[Direction]

    @classmethod
    def across(cls, sets: Mapping[int, Labelled], rng: random.Random, sizes: Sequence[int | None] = MEMORY_SIZES,
               draws: int = DRAWS) -> "Trial":
        """Two seeds' anomalies, each the other's memory."""
        if len(sets) != 2:
            raise ValueError("a trial across seeds takes the anomalies of two seeds")
        first, second = sets.values()
        return cls([_direction(first, second, rng, sizes, draws=draws),
                    _direction(second, first, rng, sizes, draws=draws)])

    @classmethod
    def leave_one_out(cls, cases: Labelled, rng: random.Random, sizes: Sequence[int | None] = MEMORY_SIZES,
                      draws: int = DRAWS) -> "Trial":
        """Confirmed cases, each ranked against the others (a memory's own export)."""
        if len(cases) < 2:
            raise ValueError("leaving one out takes at least two cases")
        return cls([_direction(cases, cases, rng, sizes, draws=draws, itself=True)])

    @property
    def anomalies(self) -> int:
        return sum(len(d.queries) for d in self.directions)

    def score(self, taxonomy: Any, weights: Any, only: str | None = None) -> Score | None:
        """The mean over every direction that asks anything."""
        found = [s for d in self.directions if (s := d.score(taxonomy, weights, only)) is not None]
        return mean(found) if found else None

    def score_taught(self, taxonomy: Any, weights: Any) -> Score | None:
        """Each fault in turn as a cause the taxonomy lacks: its anomalies can be named only from memory's cases."""
        found = [s for label in taxonomy.faults if (s := self.score(taught(taxonomy, label), weights, label))]
        return mean(found) if found else None


def cases_in(text: str) -> tuple[list[tuple[str, Any]], list[str]]:
    """(label, anomaly) of each case of an `aura memory export`, and what was wrong with the lines that are none."""
    from aura.common.schemas import Anomaly, from_builtins
    from aura.services.memory.transfer import read_cases

    found, problems = read_cases(text)
    return [(str(c.payload["label"]), from_builtins(c.payload["anomaly"], Anomaly)) for c in found], problems


Scores = tuple[Score, Score | None, Score]  # catalogued causes, causes taught (None: no catalogued case), both


def _line(label: str, scores: Scores) -> str:
    def cell(f: str) -> str:
        return " | ".join("-" if s is None else f"{getattr(s, f):.3f}" if f == "log_loss" else
                          f"{getattr(s, f):.0%}" for s in scores)

    return (f"{label:<22} log loss {cell('log_loss')}   top-1 {cell('top1')}   confident right "
            f"{cell('confident_right')}   confident wrong {cell('confident_wrong')}")


CasesOption = Annotated[Path | None, typer.Option(
    "--cases", help="An `aura memory export` file: score its confirmed cases, each against the others, instead of "
                    "the simulated spread.", exists=True, dir_okay=False)]


def calibrate_cases(
    seed: Annotated[int, typer.Option("--seed", min=0, help="Seed of one set of runs.")] = 11,
    check_seed: Annotated[int, typer.Option("--check-seed", min=0, help="Seed of the other set.")] = 12,
    jobs: Annotated[int, typer.Option("--jobs", "-j", min=1, help="Parallel processes.")] = 2,
    cases: CasesOption = None,
) -> None:
    """Measure how much a past case should count, on the anomalies of `aura calibrate-cues`' spread or on the
    cases a memory holds."""
    rng = random.Random(seed)
    if cases is not None:
        try:
            found, problems = cases_in(cases.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError) as exc:
            typer.echo(f"aura calibrate-cases: cannot read {cases}: {exc}", err=True)
            raise typer.Exit(1) from None
        for problem in problems:
            typer.echo(f"aura calibrate-cases: {cases}:{problem} (skipped)", err=True)
        try:
            trial = Trial.leave_one_out(found, rng)
        except ValueError as exc:
            typer.echo(f"aura calibrate-cases: {cases}: {exc}", err=True)
            raise typer.Exit(1) from None
        report(trial, "the rest of the memory")
        return
    from aura.lab.calibrate.cues import simulate, spread_runs

    if seed == check_seed:
        raise typer.BadParameter("the two seeds must differ", param_hint="--check-seed")
    try:
        runs = {s: spread_runs(s) for s in (seed, check_seed)}
    except ValueError as exc:
        raise typer.BadParameter(str(exc), param_hint="--seed") from None
    report(Trial.across({s: simulate(r, jobs, f"seed {s}") for s, r in runs.items()}, rng), "the other seed")


def report(trial: Trial, memory: str) -> None:
    """Score the present weights and the grid, and name the point to take."""
    import msgspec

    from aura import reasoning
    from aura.common.taxonomy import load_taxonomy

    taxonomy = load_taxonomy()
    typer.echo(f"{trial.anomalies} anomalies; memories of "
               f"{', '.join('all' if n is None else str(n) for n in MEMORY_SIZES)} cases of {memory}; "
               "each point (case_weight, case_ramp): catalogued causes | causes taught | both")

    def both(weights: Any) -> Scores:
        known, learned = trial.score(taxonomy, weights), trial.score_taught(taxonomy, weights)
        assert known is not None  # every trial asks something
        return known, learned, mean([known] if learned is None else [known, learned])

    present = reasoning.DEFAULT_WEIGHTS
    typer.echo(_line("no memory", both(msgspec.structs.replace(present, case_weight=0.0, min_case_score=1.1))))
    now = both(present)
    typer.echo(_line(f"present {present.case_weight:g}, {present.case_ramp[0]:g}-{present.case_ramp[1]:g}", now))
    grid: dict[tuple[float, float, float], Scores] = {}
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


def suggest(grid: Mapping[tuple[float, float, float], Scores], present: Scores) -> tuple[float, float, float] | None:
    """The point with the lowest log loss over both that names at least as many causes right and confidently, of
    the catalogued and of the taught, as the present weights: memory is for recognition, so fewer mistakes must
    not cost it."""
    def keeps(now: Score | None, then: Score | None) -> bool:
        return now is None or then is None or now.confident_right >= then.confident_right - 1e-9

    keeping = [p for p, (known, learned, _) in grid.items() if keeps(known, present[0]) and keeps(learned, present[1])]
    return min(keeping, key=lambda p: grid[p][2].log_loss, default=None)
