"""`aura calibrate-cues`: the taxonomy's cue weights (the `cues` tables of faults.toml), fitted to the anomalies
the detector raises on the simulator.

Every fault of the taxonomy is flown over a spread of its parameters (`SPREAD`: both signs of a drift, bias
or tilt; tethers and currents from eight directions, the stronger ones from four, some tethers from above;
every thruster), each run by the next pilot profile on a vehicle randomised away from the twin's model, the
fault starting at a random time. The detector (its shipped normative model) raises the anomaly exactly as the
service does, and the first one the fault causes is kept (as `aura bench memory` keeps it: an event the same
run without the fault raises too is skipped). The rules backend's cues of those anomalies
(aura.reasoning.cues), plus the typical samples (lab/fakes/data/samples.toml, with and without shares of
MD², counted `SAMPLE_REPEATS` times), are fitted by fit_cue_weights, pulled toward the present
weights (`--pull`), on the seeds `FITTED_SEEDS` (or those `--seed` names). The same spread at a held-out seed
(`--check-seed`, 14) tells top-1 accuracy before and after. `--recordings DIR` adds the anomalies a real
autopilot's labelled recordings raise (out of the box and commissioned on the folder's nominal recordings, as
`aura bench logs` replays them), `RECORDING_REPEATS` times each: the simulator is not the only vehicle the rules must
read, and a commissioned vehicle's anomaly is not its shipped one's.

Seeds: fault run i of `--seed S` uses seed S*1000+i, all below BENCH_SEED_BASE where the benchmarks' start.
`--write` rewrites only the `cues = {...}` lines of faults.toml, and only when the check seed's top-1 is
no worse than with the present weights.

`--ceiling` writes nothing: it asks what a cause model fitted on the spread can name at all. The same fit at each
pull of `CEILING_PULLS`, down to almost none (nearly free of the hand-set weights), is scored by its top-1 at the
fitted seeds and at the check seed; the best check-seed top-1 p bounds the characterisation score of a fault met
at a magnitude and profile not fitted on: at most 2 + 3p (each one named right at 5, each other at 2, no lead), the
bound `aura bench learning`'s second encounters meet, whose memory has seen a handful of its cause's cases where
this fit saw the spread.

`--scale-only` keeps the weights' shape and fits one factor for all of them: how confident the rules
backend should be. The fit above leaves `unknown` (and the hand-set cues) out of its softmax, so the
ranking it gives can be right more often than its probabilities say, and a belief of 0.9 is what lets
Agent A name a cause outright and Agent B ask for the confirmation. The factor minimises the log loss of
the true label at the fitted seed (SCALES); it is written when the check seed's log loss is lower and its
top-1 no worse.
"""

import random
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cache
from importlib.resources import files
from pathlib import Path
from typing import Annotated, Any

import typer

from aura.calibrate import BENCH_SEED_BASE
from aura.common.pool import pool_map
from aura.sim.faults import fault_spec

# Per fault, the parameters flown; run i of a fault flies its i-th, with profile i mod 5.
SPREAD: dict[str, tuple[str, ...]] = {
    "thruster_failure": tuple(fault_spec("thruster_failure", thruster=t) for t in (1, 2, 3, 4, 5, 6, 1, 2, 3, 4)),
    # Weak thrusters and line on the frame are the faults the detector raises least often (about 6 runs in 10), so
    # they fly twice as many runs as the others, for the fit to see as many of them.
    "thruster_degradation": tuple(fault_spec("thruster_degradation", thruster=t, efficiency=e)
                                  for t, e in [(t, 0.5) for t in range(1, 7)] + [(t, 0.3) for t in (1, 3, 5, 6)]
                                  + [(t, 0.4) for t in range(1, 7)] + [(t, 0.2) for t in (2, 4, 1, 3)]),
    # The stronger pulls and currents come from four sides: one along the vehicle's way in transit is a speed-up or
    # a slowdown with the outputs held, which the other cause gives too, so the fit must see both. A tether led up
    # to the surface also pulls the vehicle's attitude, as a shifted payload does: some pull from above.
    "tether_snag": tuple(fault_spec("tether_snag", force=f, azimuth=a, elevation=e) for f, a, e in
                         [(20, a, 0) for a in range(0, 360, 45)] + [(40, 90, 0), (40, 270, 0), (40, 180, 0), (40, 0, 0)]
                         + [(30, 180, 20), (30, 90, 30), (30, 270, 30), (30, 0, 20)]),
    "payload_shift": tuple(fault_spec("payload_shift", **{axis: v}) for axis, v in [
        ("roll", 10), ("roll", -10), ("pitch", 10), ("pitch", -10), ("roll", 20),
        ("roll", -20), ("pitch", 20), ("pitch", -20), ("roll", 15), ("pitch", -15)]),
    "magnetic_interference": tuple(fault_spec("magnetic_interference", bias=s * b) for b in (20, 30, 45, 60, 90)
                                   for s in (1, -1)),
    "buoyancy_loss": tuple(fault_spec("buoyancy_loss", mass=m)
                           for m in (0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 1.0, 1.2, 1.5, 2.0)),
    "depth_sensor_drift": tuple(fault_spec("depth_sensor_drift", rate=s * r) for r in (0.05, 0.08, 0.1, 0.15, 0.2)
                                for s in (1, -1)),
    "entanglement_drag": tuple(fault_spec("entanglement_drag", factor=f)
                               for f in (1.5, 1.75, 2.0, 2.25, 2.5, 2.75, 3.0, 3.5, 4.0, 5.0,
                                         1.6, 1.9, 2.1, 2.4, 2.6, 3.25, 3.75, 4.5, 6.0, 2.0)),
    "water_current": tuple(fault_spec("water_current", speed=v, direction=d) for v, d in
                           [(0.2, d) for d in range(0, 360, 45)] + [(0.4, 45), (0.4, 225), (0.4, 180), (0.4, 0)]),
}
SAMPLE_REPEATS = 3  # the typical samples stand for the patterns' authors: worth a few simulated runs each
# A real autopilot's fault (`--recordings`) counts as this many simulated runs: the development recordings' 20
# anomalies (10 faults, shipped and commissioned) among 275 simulated ones, at 3 each one left out of the fit in turn is
# named 18 of 20 times, against 13 by the simulator's alone, at no cost on the held-out seed's top-1 (EVALUATION.md,
# "The cue weights refitted").
RECORDING_REPEATS = 3
ONSET_S = (35.0, 70.0)  # the fault starts at a random time in here, after the detector has settled
SEEDS_PER_RUN_SEED = 1000  # run i of seed S flies scenario seed S * 1000 + i
SCALES = tuple(round(0.5 + 0.1 * i, 1) for i in range(26))  # --scale-only tries these factors, 0.5 to 3.0
# The fit's pull toward the present weights: at 0.001 on seeds 11-13 the held-out seed 14's top-1 and log loss were
# better than at 0.003 and the development seasons' dialogs shorter (EVALUATION.md, "The cue weights refitted").
PULL = 0.001
FITTED_SEEDS = (11, 12, 13)
CEILING_PULLS = (1e-4, 1e-3, 3e-3, 1e-2, 3e-2)  # --ceiling fits at these pulls toward the present weights


@dataclass(frozen=True)
class Run:
    label: str
    spec: str
    pilot: str
    seed: int
    onset: float


@dataclass(frozen=True)
class Fit:
    """The fitted weights, and top-1 accuracy on the check seed's anomalies before and after."""

    weights: dict[str, dict[str, float]]
    examples: int  # fitted on: simulated anomalies plus the typical samples
    simulated: int
    checked: int
    before: float
    after: float
    samples_first: tuple[int, int]  # (typical samples ranked first with the fitted weights, samples)
    per_fault: dict[str, tuple[int, int, int]]  # label -> (right before, right after, checked)


def spread_runs(seed: int, labels: Sequence[str] | None = None, per_fault: int | None = None) -> list[Run]:
    """The runs of the spread at `seed`: every fault of `labels` (default: all), its first `per_fault` parameters."""
    from aura.sim.pilot import PROFILES

    chosen = [(label, SPREAD[label][:per_fault]) for label in (labels or SPREAD)]
    total = sum(len(specs) for _, specs in chosen)
    if seed < 0 or (seed + 1) * SEEDS_PER_RUN_SEED > BENCH_SEED_BASE or total > SEEDS_PER_RUN_SEED:
        raise ValueError(f"calibration seeds must stay below {BENCH_SEED_BASE} (the benchmarks' start there)")
    rng = random.Random(seed)
    runs: list[Run] = []
    for label, specs in chosen:
        for i, spec in enumerate(specs):
            runs.append(Run(label, spec, PROFILES[i % len(PROFILES)], seed * SEEDS_PER_RUN_SEED + len(runs),
                            rng.uniform(*ONSET_S)))
    return runs


@cache
def _model() -> Any:
    from aura.services.detector.config import DetectorSettings
    from aura.services.detector.model import default_model

    return default_model(DetectorSettings().frame)


def _anomaly(run: Run) -> tuple[str, Any]:
    from aura.lab.bench.memory import first_anomaly

    return run.label, first_anomaly(run.spec, run.pilot, run.seed, run.onset, _model())


def simulate(runs: Sequence[Run], jobs: int = 1, label: str = "simulating faults") -> list[tuple[str, Any]]:
    """(true label, the detector's anomaly) for each run the detector caught, in a pool of `jobs`."""
    return [(truth, anomaly) for truth, anomaly in pool_map(_anomaly, runs, jobs, label) if anomaly is not None]


def typical_examples(labels: Sequence[str] | None = None) -> list[tuple[str, Any]]:
    """Agent A's typical samples, with and without shares of MD², `SAMPLE_REPEATS` times each."""
    from aura.lab.fakes.samples import TYPICAL, build

    return [(label, build(rows, shares=with_shares)) for label, rows in TYPICAL.items()
            if labels is None or label in labels for with_shares in (True, False)] * SAMPLE_REPEATS


def with_cues(taxonomy: Any, weights: Mapping[str, Mapping[str, float]]) -> Any:
    """The taxonomy with these faults' cue weights in place of its own."""
    import msgspec

    return taxonomy.__class__({label: msgspec.structs.replace(f, cues=dict(weights[label])) if label in weights
                               else f for label, f in taxonomy.faults.items()}, taxonomy.checks)


def right(examples: Sequence[tuple[str, Any]], taxonomy: Any) -> list[bool]:
    """For each example, whether the rules backend ranks its true label first."""
    from aura import reasoning

    return [reasoning.rank(anomaly, taxonomy)[0].label == truth for truth, anomaly in examples]


def fit_cue_weights(
    examples: Sequence[tuple[str, Any]],
    taxonomy: Any,
    *,
    pull: float = PULL,
    keep: float = 0.3,
    decimals: int | None = 1,
) -> dict[str, dict[str, float]]:
    """Cue weights for each taxonomy fault, fitted to labelled anomalies (e.g. the detector's, on the
    simulator with known injected faults), for the ``cues`` tables of faults.toml.

    A multinomial logistic fit of the labels on the cues, pulled toward the taxonomy's present weights
    by ``pull`` (an L2 penalty), so that faults with few or no examples keep their hand-set pattern.
    Weights are rounded to ``decimals`` (None: not rounded) and those below ``keep`` in size dropped, so the file
    stays readable.
    """
    import numpy as np
    from scipy.optimize import minimize

    from aura import reasoning

    labels = list(taxonomy.faults)
    rows = [(labels.index(label), reasoning.cues(anomaly)) for label, anomaly in examples if label in taxonomy.faults]
    if not rows:
        raise ValueError("no example carries a taxonomy label")
    x = np.array([[found[c] for c in reasoning.CUES] for _, found in rows])
    y = np.array([i for i, _ in rows])
    w0 = np.array([[taxonomy.faults[label].cues.get(c, 0.0) for c in reasoning.CUES] for label in labels])

    def loss(flat: Any) -> tuple[float, Any]:
        w = flat.reshape(w0.shape)
        s = x @ w.T
        s = s - s.max(axis=1, keepdims=True)
        p = np.exp(s)
        p /= p.sum(axis=1, keepdims=True)
        onehot = np.zeros_like(p)
        onehot[np.arange(len(y)), y] = 1.0
        nll = -float(np.log(p[np.arange(len(y)), y]).mean())
        grad = (p - onehot).T @ x / len(y) + 2.0 * pull * (w - w0)
        return nll + pull * float(((w - w0) ** 2).sum()), grad.ravel()

    fitted = minimize(loss, w0.ravel(), jac=True, method="L-BFGS-B").x.reshape(w0.shape)
    return {label: {c: float(fitted[i, j]) if decimals is None else round(float(fitted[i, j]), decimals)
                    for j, c in enumerate(reasoning.CUES) if abs(fitted[i, j]) >= keep}
            for i, label in enumerate(labels)}


def fit(taxonomy: Any, fitted_on: Sequence[tuple[str, Any]], checked_on: Sequence[tuple[str, Any]],
        samples: Sequence[tuple[str, Any]], pull: float = PULL) -> Fit:

    if not checked_on:
        raise ValueError("the check seed gave no anomaly to check on")
    weights = fit_cue_weights([*fitted_on, *samples], taxonomy, pull=pull)
    fitted = with_cues(taxonomy, weights)
    before, after = right(checked_on, taxonomy), right(checked_on, fitted)
    per_fault: dict[str, tuple[int, int, int]] = {}
    for (truth, _), b, a in zip(checked_on, before, after, strict=True):
        rb, ra, n = per_fault.get(truth, (0, 0, 0))
        per_fault[truth] = (rb + b, ra + a, n + 1)
    distinct = samples[: len(samples) // SAMPLE_REPEATS]
    return Fit(weights=weights, examples=len(fitted_on) + len(samples), simulated=len(fitted_on),
               checked=len(checked_on), before=sum(before) / len(before), after=sum(after) / len(after),
               samples_first=(sum(right(distinct, fitted)), len(distinct)), per_fault=per_fault)


@dataclass(frozen=True)
class CeilingPoint:
    pull: float
    top1_fitted: float  # on the anomalies it was fitted on
    top1_checked: float  # at the check seed


def ceiling(taxonomy: Any, fitted_on: Sequence[tuple[str, Any]], checked_on: Sequence[tuple[str, Any]],
            samples: Sequence[tuple[str, Any]], pulls: Sequence[float] = CEILING_PULLS) -> list[CeilingPoint]:
    """The fit at each pull (unrounded, every weight kept), scored at the fitted and the check seed."""
    if not fitted_on or not checked_on:
        raise ValueError("each seed must give anomalies to fit and check on")
    points = []
    for pull in pulls:
        fitted = with_cues(taxonomy, fit_cue_weights([*fitted_on, *samples], taxonomy, pull=pull, keep=0.0,
                                                     decimals=None))
        points.append(CeilingPoint(pull=pull, top1_fitted=sum(right(fitted_on, fitted)) / len(fitted_on),
                                   top1_checked=sum(right(checked_on, fitted)) / len(checked_on)))
    return points


def css_bound(top1: float) -> float:
    """The most a characterisation score can average where a share ``top1`` can be named right: 5 for those, 2 (no
    lead) for the rest."""
    return 2.0 + 3.0 * top1


def scaled(weights: Mapping[str, Mapping[str, float]], factor: float) -> dict[str, dict[str, float]]:
    return {label: {c: round(w * factor, 1) for c, w in cues.items()} for label, cues in weights.items()}


def log_loss(examples: Sequence[tuple[str, Any]], taxonomy: Any) -> float:
    """The mean -log of the belief the rules backend gives each example's true label."""
    import math

    from aura import reasoning

    if not examples:
        raise ValueError("no anomaly to score")
    total = 0.0
    for truth, anomaly in examples:
        belief = reasoning.belief_of(reasoning.rank(anomaly, taxonomy))
        total -= math.log(max(1e-12, belief.get(truth, 0.0)))
    return total / len(examples)


@dataclass(frozen=True)
class Scale:
    factor: float
    weights: dict[str, dict[str, float]]
    loss_before: float  # the check seed's log loss with the present weights
    loss_after: float
    top1_before: float
    top1_after: float


def fit_scale(taxonomy: Any, fitted_on: Sequence[tuple[str, Any]], checked_on: Sequence[tuple[str, Any]]) -> Scale:
    """One factor for every cue weight, by the log loss at the fitted seed; scored at the check seed."""
    if not checked_on:
        raise ValueError("the check seed gave no anomaly to check on")
    present = {label: dict(f.cues) for label, f in taxonomy.faults.items()}
    factor = min(SCALES, key=lambda k: log_loss(fitted_on, with_cues(taxonomy, scaled(present, k))))
    weights = scaled(present, factor)
    after = with_cues(taxonomy, weights)
    return Scale(factor=factor, weights=weights, loss_before=log_loss(checked_on, taxonomy),
                 loss_after=log_loss(checked_on, after), top1_before=sum(right(checked_on, taxonomy)) / len(checked_on),
                 top1_after=sum(right(checked_on, after)) / len(checked_on))


# --- faults.toml -------------------------------------------------------------------------------------


def faults_file() -> Path:
    """The taxonomy's faults.toml itself (an editable install links it to the source tree's)."""
    return Path(str(files("aura.common") / "data" / "faults.toml")).resolve()


def cues_line(weights: Mapping[str, float]) -> str:
    """A `cues = {...}` line, the heaviest weights first, as the file writes them."""
    ordered = sorted(weights.items(), key=lambda kv: -abs(kv[1]))
    return "cues = { " + ", ".join(f"{cue} = {w:g}" for cue, w in ordered) + " }"


def rewrite_cues(text: str, weights: Mapping[str, Mapping[str, float]]) -> str:
    """faults.toml's text with the `cues` line of each fault in `weights` replaced; every other line kept."""
    out = []
    label: str | None = None
    for line in text.splitlines(keepends=True):
        if line.startswith("[[fault]]"):
            label = None
        elif line.startswith("label = "):
            label = tomllib.loads(line)["label"]
        elif line.startswith("cues = ") and label is not None and label in weights:
            out.append(cues_line(weights[label]) + line[len(line.rstrip("\r\n")):])
            continue
        out.append(line)
    return "".join(out)


def weights_in(text: str) -> dict[str, dict[str, float]]:
    """The cue weights a faults.toml text gives each fault."""
    return {f["label"]: {k: float(v) for k, v in f.get("cues", {}).items()} for f in tomllib.loads(text)["fault"]}


def distance(a: Mapping[str, Mapping[str, float]], b: Mapping[str, Mapping[str, float]]) -> tuple[float, float]:
    """(mean, largest) absolute difference between two sets of weights, a missing weight counting as zero."""
    diffs = [abs(a.get(label, {}).get(cue, 0.0) - b.get(label, {}).get(cue, 0.0))
             for label in set(a) | set(b) for cue in set(a.get(label, {})) | set(b.get(label, {}))]
    return (sum(diffs) / len(diffs), max(diffs)) if diffs else (0.0, 0.0)


# --- the command -------------------------------------------------------------------------------------


def _report(result: Fit, committed: Mapping[str, Mapping[str, float]], seed: str, check_seed: int) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"top-1 on check seed {check_seed}")
    for column in ("fault", "before", "after", "anomalies"):
        table.add_column(column, justify="left" if column == "fault" else "right")
    for label, (b, a, n) in sorted(result.per_fault.items()):
        table.add_row(label, f"{b}/{n}", f"{a}/{n}", str(n))
    console = Console()
    console.print(table)
    mean, largest = distance(result.weights, committed)
    first, samples = result.samples_first
    console.print(
        f"fitted on {result.simulated} anomalies at seeds {seed} and {result.examples - result.simulated} typical "
        f"samples; checked on {result.checked} at seed {check_seed}: top-1 {result.before:.0%} -> "
        f"{result.after:.0%}; typical samples first {first}/{samples}; against faults.toml's weights the fit "
        f"differs by {mean:.2f} on average, {largest:.1f} at most")


def calibrate_cues(  # noqa: PLR0917 (a typer command: one parameter per option)
    seed: Annotated[list[int] | None, typer.Option("--seed", min=0, help="Seed of the runs fitted on (repeatable; "
                                                   "default 11, 12, 13).")] = None,
    check_seed: Annotated[int, typer.Option("--check-seed", min=0, help="Held-out seed of the runs checked on.")] = 14,
    pull: Annotated[float, typer.Option("--pull", min=0.0, help="The fit's pull toward the present weights (an L2 "
                                        "penalty per squared unit).")] = PULL,
    write: Annotated[bool, typer.Option("--write", help="Rewrite faults.toml's cue weights when the check seed's "
                                        "top-1 is no worse.")] = False,
    out: Annotated[Path | None, typer.Option("--out", "-o", help="Write a copy of faults.toml with the fitted "
                                             "weights here (to compare, whatever --write does).")] = None,
    base: Annotated[Path | None, typer.Option("--base", help="A faults.toml whose cue weights the fit starts from "
                                              "and is pulled toward (default: the taxonomy's own).")] = None,
    fault: Annotated[list[str] | None, typer.Option("--fault", help="Only this fault (repeatable).")] = None,
    per_fault: Annotated[int | None, typer.Option("--per-fault", min=1, help="Only the first N parameters of "
                                                  "each fault's spread.")] = None,
    jobs: Annotated[int, typer.Option("--jobs", "-j", min=1, help="Parallel processes.")] = 2,
    scale_only: Annotated[bool, typer.Option("--scale-only", help="Keep the weights' shape: fit one factor for "
                                             "all of them by the log loss (written when the check seed's is "
                                             "lower).")] = False,
    recordings: Annotated[list[Path] | None, typer.Option("--recordings", help="A folder of labelled recordings of a "
                                                          "real autopilot (as `aura bench logs` reads them): the "
                                                          "anomalies raised on its faults join the fit (repeatable)."
                                                          )] = None,
    bound: Annotated[bool, typer.Option("--ceiling", help="Write nothing: the top-1 a fit on the spread reaches at "
                                        "each pull, down to almost none, and the score that bounds.")] = False,
) -> None:
    """Fit the taxonomy's cue weights to the detector's anomalies on simulated faults."""
    from aura.common.taxonomy import load_taxonomy

    seeds = seed or list(FITTED_SEEDS)
    if check_seed in seeds:
        raise typer.BadParameter("the check seed must differ from the fitted seeds", param_hint="--check-seed")
    unknown = sorted(set(fault or ()) - set(SPREAD))
    if unknown:
        raise typer.BadParameter(f"{', '.join(unknown)}: not in the spread ({', '.join(SPREAD)})",
                                 param_hint="--fault")
    path = faults_file()
    text = path.read_text(encoding="utf-8")
    taxonomy = load_taxonomy()
    if base is not None:
        taxonomy = with_cues(taxonomy, weights_in(base.read_text(encoding="utf-8")))
    try:
        fitting = [run for s in seeds for run in spread_runs(s, fault, per_fault)]
        checking = spread_runs(check_seed, fault, per_fault)
    except ValueError as exc:
        raise typer.BadParameter(str(exc), param_hint="--seed") from None
    named = ", ".join(str(s) for s in seeds)
    # only the fit reads the recordings (not --scale-only's factor, nor --ceiling's spread): their minutes of replay and
    # commissioning are spent for it alone, and before the simulation's, so that a bad folder is said at once
    recorded = [] if scale_only or bound else _recorded(recordings or [])
    fitted_on = simulate(fitting, jobs, f"seeds {named}")
    checked_on = simulate(checking, jobs, f"check seed {check_seed}")
    if scale_only:
        _write_scale(taxonomy, fitted_on, checked_on, text, path, out=out, write=write)
        return
    if bound:
        _report_ceiling(taxonomy, fitted_on, checked_on, typical_examples(fault), seeds=named,
                        check_seed=check_seed)
        return
    try:
        result = fit(taxonomy, [*fitted_on, *recorded * RECORDING_REPEATS], checked_on, typical_examples(fault), pull)
    except ValueError as exc:
        typer.echo(f"calibration failed: {exc}", err=True)
        raise typer.Exit(1) from None
    _report(result, weights_in(text), named, check_seed)
    if recorded:
        typer.echo(f"the recordings' {len(recorded)} anomalies (fitted on, x{RECORDING_REPEATS}): top-1 "
                   f"{sum(right(recorded, taxonomy))} -> {sum(right(recorded, with_cues(taxonomy, result.weights)))}")
    present = result.before if base is None else sum(right(checked_on, load_taxonomy())) / result.checked
    if base is not None:
        typer.echo(f"faults.toml's own weights: top-1 {present:.0%} on the check seed")
    refused = (f"top-1 {result.after:.0%} is below faults.toml's own {present:.0%} on the check seed"
               if result.after < present else None)
    _save(text, result.weights, path, out=out, write=write, refused=refused, what="fitted")


def _recorded(folders: Sequence[Path]) -> list[tuple[str, Any]]:
    from aura.lab.bench.logs import RecordingError, caught_anomalies, commissioning

    try:
        return [example for folder in folders for example in caught_anomalies(folder, commissioning())]
    except RecordingError as exc:
        raise typer.BadParameter(str(exc), param_hint="--recordings") from None


def _report_ceiling(taxonomy: Any, fitted_on: Sequence[tuple[str, Any]], checked_on: Sequence[tuple[str, Any]],
                    samples: Sequence[tuple[str, Any]], *, seeds: str, check_seed: int) -> None:
    try:
        points = ceiling(taxonomy, fitted_on, checked_on, samples)
    except ValueError as exc:
        typer.echo(f"calibration failed: {exc}", err=True)
        raise typer.Exit(1) from None
    present = sum(right(checked_on, taxonomy)) / len(checked_on)
    for point in points:
        typer.echo(f"pull {point.pull:g}: top-1 {point.top1_fitted:.1%} on the {len(fitted_on)} anomalies of seeds "
                   f"{seeds} fitted on, {point.top1_checked:.1%} on the {len(checked_on)} of check seed {check_seed}")
    best = max(p.top1_checked for p in points)
    typer.echo(f"faults.toml's own weights: {present:.1%} at the check seed; the best fit {best:.1%}, so a fault met "
               f"at a magnitude and profile not fitted on scores at most {css_bound(best):.2f} (CSS, {best:.1%} named "
               f"right at 5, the rest 2)")


def _save(text: str, weights: Mapping[str, Mapping[str, float]], path: Path, *, out: Path | None, write: bool,
          refused: str | None, what: str) -> None:
    """faults.toml with these weights: to `out` whatever the check said, to itself when `write` and not refused."""
    updated = rewrite_cues(text, weights)
    if out is not None:
        out.write_text(updated, encoding="utf-8")
        typer.echo(f"wrote {out} (faults.toml with the {what} weights)")
    if not write:
        return
    if refused is not None:
        typer.echo(f"not written: {refused}", err=True)
        raise typer.Exit(1)
    if updated == text:
        typer.echo(f"{path}: the weights are unchanged")
        return
    path.write_text(updated, encoding="utf-8")
    typer.echo(f"wrote {path}")


def _write_scale(taxonomy: Any, fitted_on: Sequence[tuple[str, Any]], checked_on: Sequence[tuple[str, Any]],
                 text: str, path: Path, *, out: Path | None, write: bool) -> None:
    try:
        result = fit_scale(taxonomy, fitted_on, checked_on)
    except ValueError as exc:
        typer.echo(f"calibration failed: {exc}", err=True)
        raise typer.Exit(1) from None
    typer.echo(f"every cue weight x {result.factor:g} (log loss at the fitted seed); at the check seed: log loss "
               f"{result.loss_before:.3f} -> {result.loss_after:.3f}, top-1 {result.top1_before:.0%} -> "
               f"{result.top1_after:.0%}")
    gains = result.loss_after < result.loss_before and result.top1_after >= result.top1_before
    _save(text, result.weights, path, out=out, write=write, what="scaled",
          refused=None if gains else "the check seed's log loss is not lower, or its top-1 fell")
