"""`aura calibrate-alike`: what a similarity means (reasoning/data/alike.toml), fitted on `aura calibrate-cues`'
spread.

Each seed's anomalies are stored as memory stores them (without their raw windows) and the other seed's are
compared with them: every pair at least `RELEVANT` alike (memory's relevance floor) is one example, its two
similarity halves the inputs, whether the two share a cause the answer. A logistic model is fitted over all pairs,
then one per case label pulled toward it (`PULL`), so a label with few near neighbours keeps the overall one.
Scored on a third seed against the first two: the log loss and the reliability (predicted against observed
share, by bins) of the model, of the overall model alone and of the raw similarity fitted the same way. `--write`
writes the file when the per-label model's held-out log loss is the lowest.

Every seed is a development seed (`spread_runs` keeps them below the benchmarks').
"""

import itertools
import math
from collections import Counter, defaultdict
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from importlib.resources import files
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import msgspec
import typer

if TYPE_CHECKING:
    from aura.common.schemas import Anomaly
    from aura.reasoning.alike import Calibration, Model

RELEVANT = 0.6  # reasoning.DEFAULT_WEIGHTS.min_case_score: a case less alike does not count at all
NEAR = 0.9  # the look-alikes are counted among the neighbours at least this alike
PULL = 0.3  # L2 pull of a label's model toward the overall one (per squared unit, against summed log loss)
RIDGE = 0.01  # L2 on the overall model (keeps a separable set finite)
BINS = (0.0, 0.2, 0.4, 0.6, 0.8, 0.9, 0.95, 1.0)


@dataclass(frozen=True)
class Pair:
    truth: str  # the query anomaly's cause
    label: str  # the case's confirmed label
    where: float
    shown: float

    @property
    def raw(self) -> float:
        return 0.5 * self.where + 0.5 * self.shown

    @property
    def same(self) -> bool:
        return self.truth == self.label


def stored(anomaly: "Anomaly") -> "Anomaly":
    """The anomaly as memory keeps it with its case."""
    from aura.common.schemas import Anomaly, from_builtins
    from aura.services.memory.distill import anomaly_core

    return from_builtins(anomaly_core(anomaly), Anomaly)


def pairs(queries: Sequence[tuple[str, "Anomaly"]], memory: Sequence[tuple[str, "Anomaly"]],
          relevant: float = RELEVANT) -> list[Pair]:
    """Every query against every case of ``memory``, the pairs at least ``relevant`` alike."""
    from aura.reasoning.cases import components
    from aura.reasoning.stored_cues import read_window

    # compared as a live query meets a stored case: with the window cues the case kept
    cases = [(label, stored(a), read_window(a)) for label, a in memory]
    out = []
    for truth, anomaly in queries:
        for label, case, kept in cases:
            where, shown = components(anomaly, case, kept)
            if 0.5 * where + 0.5 * shown >= relevant:
                out.append(Pair(truth, label, where, shown))
    return out


def _logistic(x: Any, y: Any, prior: Any, pull: float) -> Any:
    """Logistic weights pulled toward ``prior``, every one but the constant's kept from going negative."""
    import numpy as np
    from scipy.optimize import minimize

    def loss(w: Any) -> tuple[float, Any]:
        z = x @ w
        p = 1.0 / (1.0 + np.exp(-z))
        nll = float(np.sum(np.logaddexp(0.0, z) - y * z))
        return nll + pull * float(((w - prior) ** 2).sum()), x.T @ (p - y) + 2.0 * pull * (w - prior)

    bounds = [(None, None)] + [(0.0, None)] * (len(prior) - 1)
    return minimize(loss, np.maximum(prior, [-np.inf] + [0.0] * (len(prior) - 1)), jac=True, method="L-BFGS-B",
                    bounds=bounds).x


def fit(found: Sequence[Pair], *, pull: float = PULL, near: float = NEAR, fitted_on: str = "") -> "Calibration":
    import numpy as np

    from aura.reasoning.alike import Calibration, Model, inputs

    if not found:
        raise ValueError("no pair of anomalies is alike enough to fit on")

    def design(chosen: Sequence[Pair]) -> tuple[Any, Any]:
        return (np.array([inputs(p.where, p.shown) for p in chosen]), np.array([float(p.same) for p in chosen]))

    x, y = design(found)
    overall = _logistic(x, y, np.zeros(x.shape[1]), RIDGE)
    labels: dict[str, Model] = {}
    for label in sorted({p.label for p in found}):
        lx, ly = design([p for p in found if p.label == label])
        w = _logistic(lx, ly, overall, pull)
        labels[label] = Model(*(round(float(v), 3) for v in w))
    return Calibration(version=1, fitted_on=fitted_on, relevant=RELEVANT, near=near,
                       overall=Model(*(round(float(v), 3) for v in overall)), labels=labels,
                       lookalikes=lookalikes(found, near))


def lookalikes(found: Iterable[Pair], near: float = NEAR) -> dict[str, dict[str, float]]:
    counts: dict[str, Counter[str]] = defaultdict(Counter)
    for p in found:
        if p.raw >= near:
            counts[p.label][p.truth] += 1
    return {label: {k: round(v / sum(c.values()), 3) for k, v in sorted(c.items()) if k != label}
            for label, c in sorted(counts.items()) if any(k != label for k in c)}


@dataclass(frozen=True)
class Scored:
    log_loss: float  # mean over the pairs
    reliability: list[tuple[str, int, float, float]]  # per bin of predicted probability: range, n, mean p, share


def score(found: Sequence[Pair], predict: Any) -> Scored:
    ps = [min(1.0 - 1e-6, max(1e-6, predict(p))) for p in found]
    loss = -sum(math.log(q if p.same else 1.0 - q) for p, q in zip(found, ps, strict=True)) / max(1, len(found))
    rows = []
    for lo, hi in itertools.pairwise(BINS):
        sel = [(q, p.same) for p, q in zip(found, ps, strict=True) if lo <= q < hi or (hi == 1.0 and q == 1.0)]
        if sel:
            rows.append((f"{lo:.2f}-{hi:.2f}", len(sel), round(sum(q for q, _ in sel) / len(sel), 3),
                         round(sum(s for _, s in sel) / len(sel), 3)))
    return Scored(round(loss, 4), rows)


def raw_model(found: Sequence[Pair]) -> Any:
    """The raw similarity alone, fitted by the same logistic model: what similarity meant before."""
    import numpy as np

    from aura.reasoning.alike import inputs

    def row(p: Pair) -> Any:
        return np.array(inputs(p.raw, p.raw)[:3:2] + inputs(p.raw, p.raw)[4:])  # the constant, raw, raw near 1

    w = _logistic(np.array([row(p) for p in found]), np.array([float(p.same) for p in found]), np.zeros(3), RIDGE)
    return lambda p: 1.0 / (1.0 + math.exp(-float(w @ row(p))))


def to_toml(calibration: "Calibration") -> str:
    def model(m: "Model") -> str:
        return ("{ " + ", ".join(f"{k} = {v}" for k, v in zip(m.__struct_fields__, msgspec.structs.astuple(m),
                                                             strict=True)) + " }")

    lines = ["# What a similarity means: the probability that two anomalies share a cause (reasoning/alike.py).",
             "# Written by `aura calibrate-alike`; development dives only.",
             f"version = {calibration.version}", f"fitted_on = {calibration.fitted_on!r}".replace("'", '"'),
             f"relevant = {calibration.relevant}", f"near = {calibration.near}",
             f"overall = {model(calibration.overall)}", "", "[labels]"]
    lines += [f"{k} = {model(m)}" for k, m in calibration.labels.items()]
    lines += ["", "[lookalikes]"]
    lines += [f"{k} = {{ {', '.join(f'{t} = {v}' for t, v in shares.items())} }}"
              for k, shares in calibration.lookalikes.items()]
    return "\n".join(lines) + "\n"


def report(fitted: "Calibration", check: Sequence[Pair]) -> Mapping[str, Scored]:
    from aura.reasoning.alike import probability

    return {
        "per label": score(check, lambda p: probability(p.where, p.shown, p.label, fitted)),
        "overall only": score(check, lambda p: fitted.overall.probability(p.where, p.shown)),
        "raw similarity": score(check, raw_model(check)),  # fitted on the check itself: its best case
    }


def calibrate_alike(
    seed: Annotated[int, typer.Option("--seed", min=0, help="Seed of one set of runs.")] = 11,
    other_seed: Annotated[int, typer.Option("--other-seed", min=0, help="Seed of the set it is compared with.")] = 12,
    check_seed: Annotated[int, typer.Option("--check-seed", min=0, help="Seed of the held-out set.")] = 13,
    jobs: Annotated[int, typer.Option("--jobs", "-j", min=1, help="Parallel processes.")] = 2,
    write: Annotated[bool, typer.Option("--write", help="Write reasoning/data/alike.toml.")] = False,
) -> None:
    """Fit what a similarity means (the probability of a shared cause) on the spread of `aura calibrate-cues`."""
    from aura.lab.calibrate.cues import simulate, spread_runs

    if len({seed, other_seed, check_seed}) != 3:
        raise typer.BadParameter("the three seeds must differ", param_hint="--check-seed")
    try:
        runs = {s: spread_runs(s) for s in (seed, other_seed, check_seed)}
    except ValueError as exc:
        raise typer.BadParameter(str(exc), param_hint="--seed") from None
    sets = {s: simulate(r, jobs, f"seed {s}") for s, r in runs.items()}
    fitted, check = fit_and_check(sets[seed], sets[other_seed], sets[check_seed],
                                  f"aura calibrate-alike --seed {seed} --other-seed {other_seed}")
    results = report(fitted, check)
    for name, s in results.items():
        typer.echo(f"{name:<16} held-out log loss {s.log_loss:.4f}   reliability (bin, n, predicted, observed): "
                   + "; ".join(f"{b} {n} {p:.2f} {o:.2f}" for b, n, p, o in s.reliability))
    if write:
        if results["per label"].log_loss > min(s.log_loss for s in results.values()):
            typer.echo("not written: the per-label model is not the best held out")
            raise typer.Exit(1)
        path = Path(str(files("aura.reasoning") / "data" / "alike.toml"))
        path.write_text(to_toml(fitted), encoding="utf-8")
        typer.echo(f"wrote {path}")


def fit_and_check(first: Sequence[tuple[str, "Anomaly"]], second: Sequence[tuple[str, "Anomaly"]],
                  held_out: Sequence[tuple[str, "Anomaly"]], fitted_on: str) -> tuple["Calibration", list[Pair]]:
    """The calibration fitted on two seeds each against the other, and the held-out pairs (the third seed
    against both)."""
    fitted = fit(pairs(first, second) + pairs(second, first), fitted_on=fitted_on)
    return fitted, pairs(held_out, [*first, *second])
