"""`aura calibrate`: the detector's normative residual model, from simulated runs or from real logs.

Simulated: many runs of the twin against vehicles that differ from its model as a real one does
(randomised hydrodynamics, mass, buoyancy and thrust; sensor noise), flown by every pilot profile,
with no faults. Run i uses seed `seed + i`, so `--seed` makes the model repeatable; calibration seeds
stay below BENCH_SEED_BASE, where the benchmark's seeds start.

From logs: `--from-log FILE.tlog...` replays nominal logs the operator vouches for through the
telemetry Assembler and the twin; with `--refine MODEL` the logs refine an existing model instead of
replacing it. Either way the file records the state vector, frame, twin mode and re-anchoring policy.
"""

import sys
import tempfile
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer

from aura.common.pool import pool_map
from aura.crosscheck import accumulate, merged
from aura.pipeline import COMMISSION_KNOBS, COMMISSION_S, Scenario, commission, pairs, replay, twin_setup
from aura.services.detector.config import DetectorSettings
from aura.services.detector.detector import POOLED
from aura.services.detector.gating import Gatekeeper
from aura.services.detector.model import Accumulator, ModelError, NormativeModel, Provenance, fit, load_model, widened
from aura.services.detector.regimes import RegimeTracker
from aura.services.detector.residuals import ResidualBuilder, default_channels
from aura.sim.pilot import PROFILES

BENCH_SEED_BASE = 1_000_000
# The residuals are gated exactly as the detector gates them; only these settings matter here.
_GATING: dict[str, Any] = {}


@dataclass(frozen=True)
class RunSums:
    """One run's residual sums: pooled, and per regime of the pilot's commands."""

    sums: dict[str, tuple[int, Any, Any]]  # regime (or POOLED) -> (n, sum, outer)
    seconds: float


def nominal_residuals(scenario: Scenario, channels: Sequence[str],
                      settings: DetectorSettings | None = None) -> tuple[Any, list[str]]:
    """The residual rows of one run that the detector would evaluate (not gated, not re-anchoring),
    and the regime of each."""
    return residual_rows(pairs(scenario), channels, settings)


# The normative model's regimes: stick state, and phase since the twin's last re-anchor (s).
TRANSIENT_S = 2.0
DEADBAND_US = 25.0
PHASE_EDGES = (0.0, 3.0, 6.0)
# The heading residual of new models (services/detector/residuals.py).
HEADING = "rate_corrected"


def residual_rows(stream: Iterator[Any], channels: Sequence[str], settings: DetectorSettings | None = None,
                  heading: str = HEADING) -> tuple[Any, list[str]]:
    s = settings or DetectorSettings()
    gate = Gatekeeper(s)
    builder = ResidualBuilder(channels, s.max_age_s, heading=heading)
    tracker = RegimeTracker(transient_s=TRANSIENT_S, deadband_us=DEADBAND_US, max_age_s=s.max_age_s,
                            phase_edges=PHASE_EDGES)
    rows, regimes = [], []
    for real, twin in stream:
        reason = gate.reason(real)
        r = builder.build(real, twin)
        regime = tracker.regime(real, twin) or POOLED
        if reason is None and not twin.reanchored:
            rows.append(r)
            regimes.append(regime)
    return np.array(rows).reshape(-1, len(channels)), regimes


# A commissioned calibration run's nominal logs fly seeds this far above the run's own.
COMMISSION_SEED_OFFSET = 500_000


def _run_sums(job: tuple[Scenario, tuple[str, ...], float | None]) -> RunSums:
    scenario, channels, commission_s = job
    if commission_s is not None:
        return _commissioned_sums(scenario, channels, commission_s)
    rows, regimes = nominal_residuals(scenario, channels)
    labels = np.asarray(regimes)
    sums = {}
    for name in {POOLED, *regimes}:
        acc = Accumulator(len(channels))
        acc.add(rows if name == POOLED else rows[labels == name])
        sums[name] = (acc.n, acc.sum, acc.outer)
    return RunSums(sums, scenario.duration)


def _commissioned_sums(scenario: Scenario, channels: tuple[str, ...], seconds: float) -> RunSums:
    """A run against a twin first fitted to `seconds` per profile of the same vehicle's nominal running."""
    with tempfile.TemporaryDirectory(prefix="aura-calibrate-") as folder:
        _, fitted = commission(scenario.seed, scenario.seed + COMMISSION_SEED_OFFSET, folder, seconds,
                               params=scenario.params)
        return _run_sums((scenario.on_commissioned(scenario.seed, fitted), channels, None))


def calibration_scenarios(runs: int, seed: int, *, params: str, duration: float, twin: dict[str, Any] | None = None,
                          link: str = "mavlink") -> list[Scenario]:
    limit = BENCH_SEED_BASE - COMMISSION_SEED_OFFSET
    if seed < 0 or seed + runs > limit:
        raise ValueError(f"calibration seeds must stay within 0..{limit - 1} (the benchmark's start at "
                         f"{BENCH_SEED_BASE}, a commissioned run's logs {COMMISSION_SEED_OFFSET} above its own)")
    return [
        Scenario(params=params, pilot=PROFILES[i % len(PROFILES)], seed=seed + i, duration=duration,
                 twin=dict(twin or {}), link=link)  # type: ignore[arg-type]
        for i in range(runs)
    ]


def sums_of(scenarios: Sequence[Scenario], channels: tuple[str, ...], jobs: int, label: str = "calibrating",
            commission_s: float | None = None) -> Any:
    """The residual sums (pooled and per regime) over all scenarios, in a pool of `jobs`, with a progress bar."""
    accs: dict[str, Any] = {}
    work = [(s, channels, commission_s) for s in scenarios]
    for r in pool_map(_run_sums, work, jobs, label):
        _merge(accs, r, len(channels))
    return accs


def _merge(accs: dict[str, Any], r: RunSums, dim: int) -> None:
    for name, (n, total, outer) in r.sums.items():
        acc = accs.setdefault(name, Accumulator(dim))
        acc.n += n
        acc.sum += total
        acc.outer += outer


def build_model(*, runs: int, seed: int, frame: str | None = None, params: str | None = None,
                duration: float = 1800.0, jobs: int = 2, shrinkage: float = 0.01,
                twin: dict[str, Any] | None = None, link: str = "mavlink",
                commission_s: float | None = None) -> NormativeModel:
    """The normative model from `runs` simulated nominal runs (what `aura calibrate` writes); with
    `commission_s`, each run against a twin first fitted to that much of its vehicle's nominal running
    per profile."""
    params = params or _params_for(frame or "vectored")
    scenarios = calibration_scenarios(runs, seed, params=params, duration=duration, twin=twin, link=link)
    model_frame, twin_mode, policy = twin_setup(scenarios[0])
    if frame is not None and frame != model_frame:
        raise ValueError(f"parameter set {params} is frame {model_frame}, not {frame}")
    channels = default_channels(model_frame, twin_mode)
    accs = sums_of(scenarios, channels, jobs, commission_s=commission_s)
    pooled = accs.pop(POOLED)
    vehicles = f"{params} randomised (hydrodynamics, mass, buoyancy, thrust, sensor noise)"
    if commission_s is not None:
        vehicles += (f"; each run's twin fitted to {commission_s:g} s per profile of its vehicle's nominal running "
                     f"({', '.join(COMMISSION_KNOBS)})")
    command = f"aura calibrate --runs {runs} --duration {duration:g} --seed {seed} --params {params} " \
              f"--shrinkage {shrinkage:g}" + (" --commissioned" if commission_s is not None else "")
    prov = Provenance(
        source="simulation", command=command, seed=seed, runs=runs, seconds_per_run=duration,
        profiles=list(PROFILES), vehicles=vehicles, rate_hz=scenarios[0].publish_hz, aura_version=_version(),
    )  # fmt: skip
    return fit(pooled, channels, frame=model_frame, twin_mode=twin_mode, reanchor=policy, shrinkage=shrinkage,
               provenance=prov, regimes=accs, transient_s=TRANSIENT_S, deadband_us=DEADBAND_US,
               phase_edges=PHASE_EDGES, heading=HEADING)


def model_from_logs(logs: Sequence[Path], *, params: str, refine: NormativeModel | None = None,
                    shrinkage: float = 0.01, twin: dict[str, Any] | None = None) -> NormativeModel:
    frame, twin_mode, policy = twin_setup(Scenario(params=params, twin=dict(twin or {})))
    channels = default_channels(frame, twin_mode)
    accs: dict[str, Accumulator] = {}
    heading = HEADING
    if refine is not None:
        refine.check(channels=channels, frame=frame, twin_mode=twin_mode, reanchor=policy)
        accs = Accumulator.from_model(refine)
        heading = refine.heading  # the logs' residuals are added to the refined model's: built alike
    per_log = []
    for path in logs:
        sums = accumulate(replay(str(path), params=params, twin=twin), channels, heading)
        if sums[POOLED].n == 0:
            typer.echo(f"{path}: no nominal, ungated residual samples (disarmed or at the surface throughout?)")
        per_log.append(sums)
    accs = merged([accs, *per_log])
    acc = accs.pop(POOLED, Accumulator(len(channels)))
    prov = Provenance(
        source="simulation+logs" if refine is not None else "logs", command=_command(),
        logs=[str(p) for p in logs], aura_version=_version(),
    )  # fmt: skip
    if refine is not None:
        prov.seed, prov.runs = refine.provenance.seed, refine.provenance.runs
        prov.seconds_per_run, prov.profiles = refine.provenance.seconds_per_run, refine.provenance.profiles
    return fit(acc, channels, frame=frame, twin_mode=twin_mode, reanchor=policy, shrinkage=shrinkage, provenance=prov,
               regimes=accs, transient_s=TRANSIENT_S, deadband_us=DEADBAND_US, phase_edges=PHASE_EDGES,
               heading=heading)


def _params_for(frame: str) -> str:
    return {"vectored": "bluerov2", "vectored_6dof": "heavy_vonbenzon2022"}.get(frame, "bluerov2")


def _command() -> str:
    return " ".join(["aura", *sys.argv[1:]]) if sys.argv and sys.argv[0].endswith("aura") else "aura calibrate"


def _version() -> str:
    try:
        return version("aura-rov")
    except PackageNotFoundError:
        return ""


def calibrate(  # noqa: PLR0917 (a typer command: one parameter per option)
    runs: Annotated[int, typer.Option("--runs", min=1, help="Simulated nominal runs.")] = 20,
    out: Annotated[Path | None, typer.Option(
        "--out", "-o", help="Model file to write (default: normative_FRAME.json here).")] = None,
    seed: Annotated[int, typer.Option("--seed", min=0, help="Run i uses seed SEED+i.")] = 1,
    frame: Annotated[str, typer.Option("--frame", help="vectored (BlueROV2) or vectored_6dof (Heavy).")] = "vectored",
    params: Annotated[str | None, typer.Option("--params", help="The twin's parameter set or TOML file.")] = None,
    duration: Annotated[float, typer.Option("--duration", min=10.0, help="Seconds per simulated run (as long as "
                                            "a dive: the twin's residuals drift over a long one).")] = 1800.0,
    from_log: Annotated[list[Path] | None, typer.Option("--from-log", help="Nominal .tlog files (repeatable).")] = None,
    refine: Annotated[Path | None, typer.Option("--refine", help="With --from-log: refine this model.")] = None,
    jobs: Annotated[int, typer.Option("--jobs", "-j", min=1, help="Parallel processes.")] = 2,
    shrinkage: Annotated[float, typer.Option("--shrinkage", min=0.0, max=1.0,
                                             help="Shrinkage of the correlations toward the identity.")] = 0.01,
    commissioned: Annotated[bool, typer.Option(
        "--commissioned", help="Simulated: fit each run's twin to its vehicle's nominal logs first, for a "
        "detector whose twin was fitted with `aura twin fit`.")] = False,
    twin_input: Annotated[str, typer.Option(
        "--twin-input", help="Simulated: the twin driven by pilot commands or by the servo outputs.")] = "pilot",
    widen: Annotated[float, typer.Option(
        "--widen", min=1.0, help="Scale every covariance by this (a shipped default for vehicles never seen).")] = 1.0,
) -> None:
    """Calibrate the detector's normative residual model (mean and regularised covariance)."""
    try:
        if from_log:
            for path in from_log:
                if not path.is_file():
                    raise typer.BadParameter(f"{path} does not exist", param_hint="--from-log")
            base = load_model(refine) if refine else None
            model = model_from_logs(from_log, params=params or _params_for(frame), refine=base, shrinkage=shrinkage)
        else:
            model = build_model(runs=runs, seed=seed, frame=frame, params=params, duration=duration, jobs=jobs,
                                shrinkage=shrinkage, commission_s=COMMISSION_S if commissioned else None,
                                twin={"input": twin_input} if twin_input != "pilot" else None)
        if widen != 1.0:
            model = widened(model, widen)
    except (ModelError, ValueError) as exc:
        typer.echo(f"calibration failed: {exc}", err=True)
        raise typer.Exit(1) from None
    target = out or Path(f"normative_{model.frame}.json")
    model.save(target)
    p = model.provenance
    typer.echo(f"wrote {target}: {len(model.channels)} channels, {p.samples} samples, frame {model.frame}, "
               f"twin {model.twin_mode}, re-anchoring {model.reanchor}, seed {p.seed}")
