"""`aura bench detect`: the detector against the whole fault taxonomy, and its false alarms.

Every fault of common/data/faults.toml x every pilot profile x magnitudes from a quarter of the
taxonomy's smallest to twice it x repeats, each on a vehicle randomised away from the twin's model,
with the fault starting at a random time after the detector has settled; then long nominal runs of
every profile for the false-alarm rate. Seeds start at BENCH_SEED_BASE, disjoint from calibration.
The chi-squared detector runs online, pair by pair, exactly as the service runs it; the baselines
(fixed per-channel threshold, CUSUM) see the same residuals and gates, with thresholds tuned on
separate nominal runs to the chi-squared detector's per-sample alarm fraction there.

A fault counts as detected when the first event at or after its onset comes within `HORIZON_S`.

An oracle says which faults the telemetry shows at all: it flies each fault case again without the
fault (the same vehicle and the same sensor noise, so the two differ by the fault's effect alone) and
calls the fault observable once some channel departs from that run by more than OBSERVABLE_SIGMAS of
its sensor noise on OBSERVABLE_SAMPLES samples in a row. A dead horizontal thruster in a hover, say,
changes nothing until it is asked to push; no detector can see it, and the detection rate over the
observable faults says how much of the gap is the detector's. Where every channel after onset is the
fault-free run's to the last bit, the fault left no trace at all: the share of faults that did leave one
is the detection rate that no detector, however good its reference, can exceed (`oracle.ceiling`).

`aura bench detect --commissioned` runs the same cases as a team that has commissioned its vehicle:
a pool of vehicles, each flown through every profile in nominal running first, recorded, and commissioned
on those logs alone by `aura commission`'s own path (lab/bench/commissioning.py: the twin identified and
driven by the outputs, the detector's model made from the logs' own residuals, one vehicle profile); every
case then runs on one of the pool's vehicles with that vehicle's profile, unadapted, and the same runs are
scored against the shipped twin and model too (`chi2_shipped`), on the same telemetry.

`aura bench detect --adapted` runs them as a team that has dived its vehicle once with the operator watching
(the paper's adaptation): a pool of vehicles, each flown through every profile with running marked nominal
and every event it raises marked a false alarm, the detector adapting as the service does; every case then
runs on one of the pool's vehicles, starting from that vehicle's adapted state with nominal running off.
With `--commissioned` too, the pool is the commissioned one and adapts against its fitted twins.
"""

import contextlib
import logging
import math
import statistics
import tempfile
import time
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from typing import Any, Literal, NotRequired, TypedDict, cast

import msgspec
import numpy as np

from aura.calibrate import BENCH_SEED_BASE
from aura.common.channels import wrap_angle
from aura.common.pool import pool_map
from aura.common.schemas import Control
from aura.common.taxonomy import load_taxonomy
from aura.common.vehicle import load_params
from aura.lab.bench.commissioning import commission_vehicle, profile_model, profile_settings, twin_overrides
from aura.lab.bench.logs import poisson_upper
from aura.pipeline import Scenario, pairs, real_samples, twin_settings
from aura.services.detector.baselines import Baseline, Cusum, FixedThreshold, tune
from aura.services.detector.baselines import statistics as baseline_stats
from aura.services.detector.config import DetectorSettings
from aura.services.detector.detector import Detector
from aura.services.detector.model import default_model
from aura.services.detector.residuals import Pairer
from aura.services.twin.core import Twin
from aura.sim.faults import fault_spec as write_spec
from aura.sim.pilot import PROFILES, profile
from aura.sim.sensors import Noise

HORIZON_S = 30.0
SCALES = (0.25, 0.5, 1.0, 2.0)  # magnitude / the taxonomy's smallest
DETECTORS: tuple[Literal["chi2", "fixed_threshold", "cusum"], ...] = ("chi2", "fixed_threshold", "cusum")
UNADAPTED = "chi2_unadapted"  # with --adapted: the chi-squared detector on the same runs from the model alone
SHIPPED = "chi2_shipped"  # with --commissioned: the chi-squared detector on the same telemetry, shipped twin and model
# With --commissioned, the same detector at other per-sample false-alarm probabilities beside the configured one, on
# the same telemetry: what the false alarms cost in detection either way (`trade_off`).
SWEEP = (1e-6, 1e-10, 1e-12)
# Where the dead-thruster delay target applies: a manoeuvre of these profiles (RC channel index, 1-based).
MANOEUVRES = {"yaw": (4,), "transit": (4, 5)}
POOL_VEHICLES = 30  # the commissioned or adapted pool
ADAPT_S = 120.0  # each profile's marked-nominal flight in a pool vehicle's adaptation dive
# Each profile's nominal dive a pool vehicle is commissioned on: 10 min of each simulated profile flies the
# minutes `aura commission` asks for (its NEEDED_MIN; strafes aside, which the simulated pilots barely fly).
COMMISSION_DIVE_S = 600.0
OBSERVABLE_SIGMAS = 3.0
OBSERVABLE_SAMPLES = 3
SERVO_SIGMA_US = 5.0  # the oracle's scale for the outputs: their sample-to-sample jitter in a hover is 2-6 µs


def swept(p: float) -> str:
    """The name a swept detector is scored under."""
    return f"chi2_p{p:g}"


_SCORED = (*DETECTORS, UNADAPTED, SHIPPED, *(swept(p) for p in SWEEP))


@dataclass(frozen=True)
class DetectRun:
    label: str
    spec: str
    scale: float
    pilot: str
    seed: int
    onset: float
    manoeuvre: bool
    duration: float
    vehicle_seed: int | None = None  # a pool's vehicle; None: the case's own
    profile: str | None = None  # that vehicle's profile folder (commissioned): its twin, drive and model

    def scenario(self) -> Scenario:
        run = Scenario(pilot=self.pilot, faults=(self.spec,) if self.spec else (), fault_at=self.onset,
                       seed=self.seed, duration=self.duration, vehicle_seed=self.vehicle_seed)
        if self.vehicle_seed is None or self.profile is None:
            return run
        return run.with_(twin={**run.twin, **twin_overrides(self.profile)})


@dataclass
class Outcome:
    case: DetectRun
    samples: int = 0
    seconds_pre_onset: float = 0.0  # evaluated (ungated) nominal time before onset
    false_alarms: dict[str, int] = field(default_factory=lambda: dict.fromkeys(_SCORED, 0))
    delay: dict[str, float | None] = field(default_factory=lambda: dict.fromkeys(_SCORED))
    detector_s: float = 0.0  # wall time spent in the online detector
    observable: float | None = None  # s after onset when the oracle first sees the fault (None: never)
    leaves_trace: bool = False  # some channel after onset differs from the same run without the fault
    hold_md2: float = 0.0  # the hold test's MD² summed over the evaluated samples before onset
    hold_samples: int = 0
    samples_pre_onset: int = 0
    raised_by: str | None = None  # the test that raised the chi-squared detector's first event after onset
    # The chi-squared detector's false alarms: (t, the test, the channel with the largest share of MD²).
    alarms: list[tuple[float, str, str]] = field(default_factory=list)


def fault_spec(label: str, scale: float, rng: Any, n_thrusters: int) -> str:
    """A `--fault` spec for `label` at `scale` x the taxonomy's smallest magnitude."""
    fault = load_taxonomy().fault(label)
    base = fault.min_magnitude.value if fault.min_magnitude else 1.0
    thruster = int(rng.integers(1, n_thrusters + 1))
    sign = 1.0 if rng.random() < 0.5 else -1.0
    az = float(rng.uniform(0.0, 360.0))
    if label == "thruster_failure":
        return write_spec(label, thruster=thruster)
    if label == "thruster_degradation":
        return write_spec(label, thruster=thruster, efficiency=max(0.0, 1.0 - (1.0 - base) * scale))
    if label == "tether_snag":
        return write_spec(label, {"azimuth": 0, "elevation": 0}, force=base * scale, azimuth=az,
                          elevation=rng.uniform(-30, 30))
    if label == "payload_shift":
        axis = "roll" if rng.random() < 0.5 else "pitch"
        return write_spec(label, **{axis: sign * base * scale})
    if label == "magnetic_interference":
        return write_spec(label, bias=sign * base * scale)
    if label == "entanglement_drag":
        return write_spec(label, factor=1.0 + (base - 1.0) * scale)
    if label == "water_current":
        return write_spec(label, {"direction": 0}, speed=base * scale, direction=az)
    param = fault.min_magnitude.param if fault.min_magnitude else "value"
    return write_spec(label, **{param: base * scale})


def _onset(pilot: str, rng: Any, manoeuvre: bool) -> float:
    """A random onset after settling; with `manoeuvre`, one well inside a yaw or transit manoeuvre."""
    fly = profile(pilot)
    axes = MANOEUVRES.get(pilot, ())
    for _ in range(1000):
        t = float(rng.uniform(30.0, 90.0))
        if not manoeuvre or all(any(fly(x)[1][a - 1] != 1500.0 for a in axes) for x in (t - 0.5, t, t + 1.0)):
            return t
    raise ValueError(f"profile {pilot} has no manoeuvre between 30 and 90 s")


def seed_base(seed: int) -> int:
    """The first seed of the bench at `--seed`: every run, vehicle and dive of it draws from a block of its own."""
    return BENCH_SEED_BASE + seed * 100_000


def cases(quick: bool, seed: int) -> tuple[list[DetectRun], list[DetectRun], list[DetectRun]]:
    """(fault cases, nominal false-alarm runs, nominal tuning runs), all on seeds from BENCH_SEED_BASE."""
    labels = load_taxonomy().labels
    repeats = 1 if quick else 3
    profiles = ("yaw",) if quick else PROFILES
    scales = (1.0,) if quick else SCALES
    base = seed_base(seed)
    rng = np.random.default_rng(base)
    faults: list[DetectRun] = []
    i = 0
    for label in labels:
        for pilot in profiles:
            for scale in scales if label != "thruster_failure" else (1.0,):
                for _ in range(repeats if label != "thruster_failure" else repeats * len(scales)):
                    i += 1
                    manoeuvre = label == "thruster_failure" and pilot in MANOEUVRES
                    onset = _onset(pilot, rng, manoeuvre)
                    faults.append(DetectRun(label, fault_spec(label, scale, rng, 6), scale, pilot, base + i, onset,
                                       manoeuvre, onset + HORIZON_S))
    nominal_s = 600.0 if quick else 1800.0
    n_nominal = 1 if quick else 60  # 60 x 30 min = 30 h, every profile alike
    nominal = [DetectRun("nominal", "", 0.0, PROFILES[j % len(PROFILES)], base + 50_000 + j, math.inf, False, nominal_s)
               for j in range(n_nominal)]
    n_tune = 1 if quick else 10
    tune = [DetectRun("tuning", "", 0.0, PROFILES[j % len(PROFILES)], base + 80_000 + j, math.inf, False,
                 300.0 if quick else 600.0)
            for j in range(n_tune)]
    return faults, nominal, tune


def _commission_job(job: tuple[int, int, str, float, bool]) -> Any:
    """One pool vehicle's nominal dives recorded and commissioned (`aura commission`): what its profile says."""
    _quiet()
    vehicle_seed, log_seed, folder, seconds, quick = job
    return commission_vehicle(vehicle_seed, log_seed, folder, seconds, quick=quick)


class CommissioningSummary(TypedDict):
    vehicles: int
    seconds_per_profile: float
    knobs: list[str]
    widened_median: float  # the profiles' model variance widening, in commissioning's own held-out check
    holdout_events_unwidened: int  # over the pool, before that widening
    at_bound: int  # knobs at a bound, over the pool
    ill_determined: int
    still_needed: dict[str, int]  # by manoeuvre, the vehicles whose commissioning asked for more of it
    wall_s: float
    fitted: dict[str, dict[str, float]]  # by vehicle seed


class AdaptationSummary(TypedDict):
    vehicles: int
    seconds_per_profile: float
    updates_median: float
    false_alarms_marked: int


class DetectorFigures(TypedDict):
    """One detector's figures (None: nothing to measure it on)."""

    detection_rate: float | None
    detection_rate_by_label: dict[str, float]
    detection_rate_observable: float | None
    median_delay_s: dict[str, float | None]
    dead_thruster_manoeuvre_median_delay_s: float | None
    tether_snag_median_delay_s: float | None
    detection_rate_vs_magnitude: dict[str, dict[str, float]]  # by label, then "0.5x"
    false_alarms: int
    false_alarms_per_hour: float | None
    false_alarms_per_hour_95_upper: float | None


class TradeOff(TypedDict):
    false_alarm_probability: float
    detection_rate_observable: float | None
    dead_thruster_manoeuvre_median_delay_s: float | None
    false_alarms: int
    false_alarms_per_hour: float | None
    false_alarms_per_hour_95_upper: float | None


class Chi2Figures(DetectorFigures):
    samples_per_s: int
    samples_per_s_in_runs: int | None


class HoldFigures(TypedDict):
    sigma: float
    nominal_sigma: float | None
    watched_share: float | None
    raised_share_by_label: dict[str, float | None]


class OracleFigures(TypedDict):
    observable_share: float | None
    observable_share_by_label: dict[str, float | None]
    median_delay_s: dict[str, float | None]
    sigmas: float
    samples: int
    ceiling: float | None
    traceless_by_label: dict[str, int]


class ModelInfo(TypedDict):
    frame: str
    twin_mode: str
    reanchor: str
    seed: int | None
    runs: int
    command: str


class SettingsInfo(TypedDict):
    false_alarm_probability: float
    persistence: str
    rearm_s: float
    settling_s: float


class RunsInfo(TypedDict):
    fault: int
    nominal: int
    tuning: int
    profiles: list[str]
    seed_base: int


class DetectFigures(TypedDict):
    """What `aura bench detect` measures: each detector's figures by its name (DETECTORS, UNADAPTED), the
    chi-squared detector's also on top."""

    model: ModelInfo
    settings: SettingsInfo
    runs: RunsInfo
    nominal_hours: float
    baseline_tuning: dict[str, float]  # alarm_fraction, tuning_samples, and each baseline's threshold
    commissioning: NotRequired[CommissioningSummary]  # with --commissioned
    adaptation: NotRequired[AdaptationSummary]  # with --adapted
    oracle: OracleFigures
    hold: HoldFigures
    chi2: Chi2Figures
    fixed_threshold: DetectorFigures
    cusum: DetectorFigures
    chi2_unadapted: NotRequired[DetectorFigures]  # with --adapted
    chi2_shipped: NotRequired[DetectorFigures]  # with --commissioned
    bounds: NotRequired["Bounds"]  # with --commissioned
    trade_off: NotRequired[list[TradeOff]]  # with --commissioned
    detection_rate: float | None
    detection_rate_observable: float | None
    median_delay_s: dict[str, float | None]
    false_alarms_per_hour: float | None
    false_alarms_per_hour_95_upper: float | None
    samples_per_s: int
    dead_thruster_manoeuvre_median_delay_s: float | None


Pool = list[tuple[int, str | None]]  # each pool vehicle's seed, and its vehicle profile's folder if commissioned


def pool_vehicles(quick: bool, seed: int) -> list[int]:
    base = seed_base(seed)
    return [base + 90_000 + v for v in range(1 if quick else POOL_VEHICLES)]


def on_pool(pool: Pool, *groups: list[DetectRun]) -> list[list[DetectRun]]:
    """Each group's cases spread over the pool's vehicles in turn."""
    return [[replace(c, vehicle_seed=pool[i % len(pool)][0], profile=pool[i % len(pool)][1])
             for i, c in enumerate(group)] for group in groups]


def commissioned_pool(faults: list[DetectRun], nominal: list[DetectRun], tuning: list[DetectRun], *, quick: bool,
                      seed: int, folder: str, workers: int
                      ) -> tuple[list[DetectRun], list[DetectRun], list[DetectRun], CommissioningSummary]:
    """The same cases on a commissioned pool of vehicles, each against a twin fitted to its nominal logs."""
    base = seed_base(seed)
    seconds = 60.0 if quick else COMMISSION_DIVE_S
    start = time.perf_counter()
    jobs = [(v, base + 95_000 + 10 * i, folder, seconds, quick) for i, v in enumerate(pool_vehicles(quick, seed))]
    made = list(pool_map(_commission_job, jobs, workers, "commissioning: each vehicle's dives, `aura commission`"))
    pool: Pool = [(m["vehicle_seed"], m["profile"]) for m in made]
    faults, nominal, tuning = on_pool(pool, faults, nominal, tuning)
    summary: CommissioningSummary = {
        "vehicles": len(pool), "seconds_per_profile": seconds, "knobs": sorted(made[0]["knobs"]),
        "widened_median": statistics.median(m["widened"] for m in made),
        "holdout_events_unwidened": sum(m["holdout_events_unwidened"] for m in made),
        "at_bound": sum(len(m["at_bound"]) for m in made),
        "ill_determined": sum(len(m["ill_determined"]) for m in made),
        "still_needed": dict(sorted(Counter(what for m in made for what in m["short_of"]).items())),
        "wall_s": round(time.perf_counter() - start, 1),
        "fitted": {str(m["vehicle_seed"]): {k: round(x, 3) for k, x in m["knobs"].items()} | {"widened": m["widened"]}
                   for m in made},
    }
    return faults, nominal, tuning, summary


def _adapt_job(job: tuple[int, str | None, int, Any, float]) -> tuple[int, Any, int]:
    """One pool vehicle's adaptation dive: (vehicle seed, the detector's adapted state, events marked false alarms).

    Every profile is flown with running marked nominal, one flight after another as one detector would see
    them across restarts, and the operator marks every event a false alarm (the vehicle is healthy)."""
    _quiet()
    vehicle_seed, profile, flight_seed, model, seconds = job
    state = None
    marked = 0
    for i, pilot in enumerate(PROFILES):
        flight = DetectRun("adaptation", "", 0.0, pilot, flight_seed + i, math.inf, False, seconds,
                      vehicle_seed=vehicle_seed, profile=profile)
        det = _detector(model, state, profile)
        det.control(Control(command="nominal", nominal=True, by="bench"))
        for real, twin in _pairs(flight):
            step = det.step(real, twin)
            if step.anomaly is not None:
                det.control(Control(command="false_alarm", anomaly_id=step.anomaly.id, by="bench"))
                marked += 1
        det.control(Control(command="nominal", nominal=False, by="bench"))
        state = msgspec.structs.replace(det.state(), events=[])
    return vehicle_seed, state, marked


def adapted_states(pool: Pool, model: Any, *, quick: bool, seed: int, workers: int) -> tuple[dict[int, Any],
                                                                                             AdaptationSummary]:
    """Each pool vehicle's adapted detector state after its adaptation dive, and a summary of the dives."""
    base = seed_base(seed)
    seconds = 30.0 if quick else ADAPT_S
    jobs = [(v, params, base + 97_000 + 10 * i, model, seconds) for i, (v, params) in enumerate(pool)]
    done = list(pool_map(_adapt_job, jobs, workers, "adaptation: each vehicle's marked-nominal dive"))
    states = {v: state for v, state, _ in done}
    summary: AdaptationSummary = {"vehicles": len(pool), "seconds_per_profile": seconds,
               "updates_median": statistics.median(state.updates for _, state, _ in done),
               "false_alarms_marked": sum(m for _, _, m in done)}
    return states, summary


def _pairs(case: DetectRun) -> Iterator[Any]:
    return pairs(case.scenario())


def _model(case: DetectRun, model: Any) -> Any:
    """The model a case's detector runs: its vehicle profile's, else the bench's."""
    return profile_model(case.profile) if case.profile is not None else model


def _detector(model: Any, state: Any, profile: str | None = None, false_alarm_probability: float | None = None) -> Any:
    """The detector a case runs: the model's (with a vehicle profile, the profile's, as a service loads it), or a
    pool vehicle's adapted one; at another per-sample false-alarm probability where one is given."""
    settings = profile_settings(profile) if profile is not None else DetectorSettings()
    if false_alarm_probability is not None:
        settings = msgspec.structs.replace(settings, false_alarm_probability=false_alarm_probability)
    det = Detector(profile_model(profile) if profile is not None else model, settings)
    if state is not None:
        det.restore(state)
    return det


def _tuning_job(job: tuple[DetectRun, Any, Any]) -> tuple[Any, int, int]:
    """Residuals of one tuning run, and how many samples the chi-squared detector saw exceed."""
    case, model, state = job
    det = _detector(model, state, case.profile)
    model = det.model
    rows, exceed = [], 0
    for real, twin in _pairs(case):
        step = det.step(real, twin)
        if step.md2 is not None and step.residual is not None:
            rows.append(step.residual)
            exceed += step.exceed
    return np.array(rows).reshape(-1, len(model.channels)), len(rows), exceed


def _quiet() -> None:
    """The vehicle's own STATUSTEXTs (a compass anomaly, say) are the telemetry's to log, not the bench's."""
    logging.getLogger("aura.telemetry").setLevel(logging.ERROR)


def _run_job(job: tuple[DetectRun, Any, dict[str, float], Any]) -> Outcome:
    _quiet()
    case, model, thresholds, state = job
    det = _detector(model, state, case.profile)
    unadapted = _detector(model, None, case.profile) if state is not None else None
    # Beside a commissioned vehicle's detector, the shipped twin and model on the same telemetry.
    shipped = (Detector(model), Twin(load_params("bluerov2"), twin_settings(Scenario()))) if case.profile else None
    sweep = {swept(p): _detector(model, state, case.profile, p) for p in SWEEP} if case.profile else {}
    s = det.settings
    k, n, rearm = s.persistence_k, s.persistence_n, s.rearm_s
    own = det.model
    baselines: dict[str, Baseline] = {
        "fixed_threshold": FixedThreshold(own.mu, own.sigma, threshold=thresholds["fixed_threshold"], k=k, n=n,
                                          rearm_s=rearm),
        "cusum": Cusum(own.mu, own.sigma, threshold=thresholds["cusum"], k=k, n=n, rearm_s=rearm),
    }
    out = Outcome(case)
    onset = case.onset
    last_t: float | None = None
    spent = 0.0
    after_onset: dict[float, Any] = {}
    for real, twin in _pairs(case):
        if case.spec and real.t >= onset:
            after_onset[real.t] = real
        if shipped is not None and (shipped_twin := shipped[1].predict(real)) is not None:
            _score(out, SHIPPED, real.t, onset, shipped[0].step(real, shipped_twin).anomaly is not None)
        t0 = time.perf_counter()
        step = det.step(real, twin)
        spent += time.perf_counter() - t0
        out.samples += 1
        t = step.t
        if step.md2 is not None and t < onset:
            if last_t is not None:
                out.seconds_pre_onset += t - last_t
            out.samples_pre_onset += 1
            if step.hold_md2 is not None:
                out.hold_md2 += step.hold_md2
                out.hold_samples += 1
        last_t = t
        _score(out, "chi2", t, onset, step.anomaly is not None)
        if step.anomaly is not None and t < onset:
            top = max(step.anomaly.contributions.items(), key=lambda kv: kv[1], default=("", 0.0))[0]
            out.alarms.append((round(t, 1), step.anomaly.test, top))
        if step.anomaly is not None and out.raised_by is None and out.delay["chi2"] is not None:
            out.raised_by = step.anomaly.test
        if unadapted is not None:
            _score(out, UNADAPTED, t, onset, unadapted.step(real, twin).anomaly is not None)
        for name, other in sweep.items():
            _score(out, name, t, onset, other.step(real, twin).anomaly is not None)
        for name, b in baselines.items():
            if step.skipped:
                continue
            trig = b.update(t, step.residual if step.gated is None else None)
            _score(out, name, t, onset, trig is not None)
    out.detector_s = spent
    if case.spec:
        out.observable, out.leaves_trace = oracle_view(case, after_onset, model.channels)
    return out


def _noise_sigmas(channels: list[str]) -> dict[str, float]:
    noise = Noise()
    by_kind = {"roll": noise.attitude, "pitch": noise.attitude, "yaw": noise.heading, "depth": noise.depth,
               "climb": noise.climb, "vn": noise.velocity, "ve": noise.velocity, "vd": noise.velocity}
    return {c: by_kind.get(c, noise.rate if c.endswith("_rate") else SERVO_SIGMA_US) for c in channels}


def oracle_view(case: DetectRun, faulty: dict[float, Any], channels: list[str]) -> tuple[float | None, bool]:
    """When the fault first shows (s after onset) against the same run without it, or None; and whether
    any channel after onset differs from that run at all."""
    sigmas = _noise_sigmas(channels)
    run = 0
    traced = False
    for clean in real_samples(case.scenario().with_(faults=())):
        real = faulty.get(clean.t)
        if real is None:
            continue
        departs = False
        for name, sigma in sigmas.items():
            a, b = real.values.get(name), clean.values.get(name)
            if a is not None and b is not None:
                d = a.value - b.value
                d = wrap_angle(d) if name in ("roll", "pitch", "yaw") else d
                traced |= d != 0.0
                departs |= abs(d) > OBSERVABLE_SIGMAS * sigma
        run = run + 1 if departs else 0
        if run >= OBSERVABLE_SAMPLES:
            return clean.t - case.onset, True
    return None, traced


def _score(out: Outcome, name: str, t: float, onset: float, raised: bool) -> None:
    if not raised:
        return
    if t < onset:
        out.false_alarms[name] += 1
    elif out.delay[name] is None and t - onset <= HORIZON_S:
        out.delay[name] = t - onset


def throughput(model: Any, seconds: float = 120.0) -> float:
    """Pairs per second through the online detector alone (pairing, residuals, MD², persistence), one core."""
    stream = list(pairs(Scenario(pilot="mission", seed=BENCH_SEED_BASE - 1, duration=seconds)))
    det = Detector(model)
    pairer = Pairer()
    start = time.perf_counter()
    for real, twin in stream:
        pairer.feed(twin)
        for r, w in pairer.feed(real).pairs:
            det.step(r, w)
    return len(stream) / (time.perf_counter() - start)


def run(quick: bool, seed: int, *, commissioned: bool = False, adapted: bool = False) -> DetectFigures:
    """The benchmark; with `commissioned`, on a pool of vehicles whose twins were fitted first; with `adapted`,
    on a pool of vehicles whose detector adapted in a marked-nominal dive first."""
    folder = tempfile.TemporaryDirectory(prefix="aura-commission-") if commissioned else contextlib.nullcontext()
    with folder as commission_folder:
        return _run(quick, seed, commission_folder, adapted)


def _run(quick: bool, seed: int, commission_folder: str | None, adapted: bool = False) -> DetectFigures:
    # Commissioned vehicles run their own profiles' models; the bench's model is then the shipped one beside them.
    settings = DetectorSettings()
    model = default_model(settings.frame)
    workers = 2
    faults, nominal, tuning = cases(quick, seed)
    commissioning: CommissioningSummary | None = None
    if commission_folder is not None:
        # The figure is at the taxonomy's smallest magnitudes (every profile): the plain bench's cases there, the
        # same seeds; the magnitude curve stays the plain bench's, which keeps this run to about an hour.
        faults = [c for c in faults if c.scale == 1.0]
        faults, nominal, tuning, commissioning = commissioned_pool(faults, nominal, tuning, quick=quick, seed=seed,
                                                            folder=commission_folder, workers=workers)
    states: dict[int, Any] = {}
    adaptation: AdaptationSummary | None = None
    if adapted:
        # the commissioned pool if there is one, else a pool of vehicles against the shipped twin
        pool: Pool = sorted({(v, c.profile) for c in faults if (v := c.vehicle_seed) is not None},
                            key=lambda vehicle: vehicle[0])
        if not pool:
            pool = [(v, None) for v in pool_vehicles(quick, seed)]
            faults, nominal, tuning = on_pool(pool, faults, nominal, tuning)
        states, adaptation = adapted_states(pool, model, quick=quick, seed=seed, workers=workers)

    def state(case: DetectRun) -> Any:
        return states.get(case.vehicle_seed) if case.vehicle_seed is not None else None

    # Baselines: thresholds at the chi-squared detector's per-sample alarm fraction on the tuning runs.
    tuned = list(pool_map(_tuning_job, [(c, model, state(c)) for c in tuning], workers, "tuning baselines"))
    n_tune = sum(n for _, n, _ in tuned)
    exceed = sum(e for _, _, e in tuned)
    fraction = exceed / n_tune if exceed else settings.false_alarm_probability
    # Each run's residuals against its own detector's model (a commissioned vehicle's profile, or the bench's).
    models = [_model(c, model) for c in tuning]
    thresholds: dict[str, float] = {
        name: tune(np.concatenate([baseline_stats(name, m.mu, m.sigma, [r]) for m, (r, _, _) in zip(models, tuned,
                                                                                                   strict=True)]),
                   fraction)
        for name in DETECTORS[1:]}

    outcomes = list(pool_map(_run_job, [(c, model, thresholds, state(c)) for c in [*faults, *nominal]], workers,
                              "fault and nominal runs"))
    fault_out = [o for o in outcomes if o.case.label not in ("nominal",)]
    hours = sum(o.seconds_pre_onset for o in outcomes) / 3600.0
    samples = sum(o.samples for o in outcomes)
    result: dict[str, Any] = {
        "model": {"frame": model.frame, "twin_mode": model.twin_mode, "reanchor": model.reanchor,
                  "seed": model.provenance.seed, "runs": model.provenance.runs, "command": model.provenance.command},
        "settings": {"false_alarm_probability": settings.false_alarm_probability,
                     "persistence": f"{settings.persistence_k} of {settings.persistence_n}",
                     "rearm_s": settings.rearm_s, "settling_s": settings.settling_s},
        "runs": {"fault": len(fault_out), "nominal": len(nominal), "tuning": len(tuning),
                 "profiles": sorted({c.pilot for c in faults}), "seed_base": seed_base(seed)},
        "nominal_hours": round(hours, 2),
        "baseline_tuning": {"alarm_fraction": fraction, "tuning_samples": n_tune, **thresholds},
    }
    if commissioning is not None:
        result["commissioning"] = commissioning
    if adaptation is not None:
        result["adaptation"] = adaptation
    result["oracle"] = _oracle(fault_out)
    result["hold"] = _hold(settings.hold_sigma, outcomes, fault_out)
    for name in (*DETECTORS, *((UNADAPTED,) if adapted else ()), *((SHIPPED,) if commissioning else ())):
        result[name] = _figures(name, fault_out, outcomes, hours)
    if commissioning is not None:
        result["bounds"] = bounds(fault_out, outcomes)
        result["trade_off"] = trade_off(settings.false_alarm_probability, fault_out, outcomes, hours)
    det_time = sum(o.detector_s for o in outcomes)
    result["chi2"]["samples_per_s"] = round(throughput(model, 60.0 if quick else 300.0))
    result["chi2"]["samples_per_s_in_runs"] = round(samples / det_time) if det_time > 0 else None
    # Top-level figures are the chi-squared detector's, as the issue names them.
    for key in ("detection_rate", "detection_rate_observable", "median_delay_s", "false_alarms_per_hour",
                "false_alarms_per_hour_95_upper", "samples_per_s"):
        result[key] = result["chi2"][key]
    result["dead_thruster_manoeuvre_median_delay_s"] = result["chi2"]["dead_thruster_manoeuvre_median_delay_s"]
    return cast(DetectFigures, result)  # built key by key above, the detectors' by name


def _figures(name: str, fault_out: list[Outcome], outcomes: list[Outcome], hours: float) -> DetectorFigures:
    at_min = [o for o in fault_out if o.case.scale == 1.0]
    detected = [o for o in at_min if o.delay[name] is not None]
    by_label: dict[str, list[Outcome]] = {}
    for o in at_min:
        by_label.setdefault(o.case.label, []).append(o)
    delays = {label: _median([o.delay[name] for o in os]) for label, os in by_label.items()}
    rates = {label: round(sum(o.delay[name] is not None for o in os) / len(os), 3) for label, os in by_label.items()}
    curve: dict[str, dict[str, float]] = {}
    for label in by_label:
        curve[label] = {}
        for scale in sorted({o.case.scale for o in fault_out if o.case.label == label}):
            os = [o for o in fault_out if o.case.label == label and o.case.scale == scale]
            curve[label][f"{scale:g}x"] = round(sum(o.delay[name] is not None for o in os) / len(os), 3)
    seen = [o for o in at_min if o.observable is not None]
    manoeuvre = [o.delay[name] for o in fault_out if o.case.label == "thruster_failure" and o.case.manoeuvre]
    snag = [o.delay[name] for o in at_min if o.case.label == "tether_snag"]
    count = sum(o.false_alarms[name] for o in outcomes)
    return {
        "detection_rate": round(len(detected) / len(at_min), 3) if at_min else None,
        "detection_rate_by_label": rates,
        # over the faults at the smallest magnitudes that the oracle sees
        "detection_rate_observable": _share([o.delay[name] is not None for o in seen]),
        "median_delay_s": delays,
        "dead_thruster_manoeuvre_median_delay_s": _median(manoeuvre),
        "tether_snag_median_delay_s": _median(snag),
        "detection_rate_vs_magnitude": curve,
        "false_alarms": count,
        "false_alarms_per_hour": round(count / hours, 4) if hours > 0 else None,
        "false_alarms_per_hour_95_upper": round(poisson_upper(count) / hours, 4) if hours > 0 else None,
    }


def trade_off(configured: float, fault_out: list[Outcome], outcomes: list[Outcome],
              hours: float) -> list[TradeOff]:
    """The detector at each per-sample false-alarm probability on the same telemetry, the configured one among them,
    most sensitive first: whether any setting meets both the detection and the false-alarm figure."""
    points = []
    for p, name in sorted([(configured, "chi2"), *((p, swept(p)) for p in SWEEP)], reverse=True):
        figures = _figures(name, fault_out, outcomes, hours)
        points.append(TradeOff(false_alarm_probability=p,
                               detection_rate_observable=figures["detection_rate_observable"],
                               dead_thruster_manoeuvre_median_delay_s=figures["dead_thruster_manoeuvre_median_delay_s"],
                               false_alarms=figures["false_alarms"],
                               false_alarms_per_hour=figures["false_alarms_per_hour"],
                               false_alarms_per_hour_95_upper=figures["false_alarms_per_hour_95_upper"]))
    return points


def _hold(sigma: float, outcomes: list[Outcome], fault_out: list[Outcome]) -> HoldFigures:
    """The hold test: its spread in nominal running (what `hold_sigma` should be: MD² averages 2 when it is
    right), how much of the running it watches, and which faults it raised first."""
    n = sum(o.hold_samples for o in outcomes)
    mean = sum(o.hold_md2 for o in outcomes) / n if n else None
    evaluated = sum(o.samples_pre_onset for o in outcomes)
    raised: dict[str, list[bool]] = {}
    for o in fault_out:
        if o.raised_by is not None:
            raised.setdefault(o.case.label, []).append(o.raised_by == "hold")
    return {
        "sigma": sigma,
        "nominal_sigma": round(sigma * math.sqrt(mean / 2.0), 4) if mean is not None else None,
        "watched_share": round(n / evaluated, 3) if evaluated else None,  # of the evaluated nominal samples
        "raised_share_by_label": {label: _share(flags) for label, flags in sorted(raised.items())},
    }


def _oracle(fault_out: list[Outcome]) -> OracleFigures:
    """What the oracle sees of the faults at the smallest magnitudes."""
    by_label: dict[str, list[Outcome]] = {}
    for o in fault_out:
        if o.case.scale == 1.0:
            by_label.setdefault(o.case.label, []).append(o)
    return {
        "observable_share": _share([o.observable is not None for os in by_label.values() for o in os]),
        "observable_share_by_label": {label: _share([o.observable is not None for o in os])
                                      for label, os in by_label.items()},
        "median_delay_s": {label: _median([o.observable for o in os]) for label, os in by_label.items()},
        "sigmas": OBSERVABLE_SIGMAS, "samples": OBSERVABLE_SAMPLES,
        "ceiling": _share([o.leaves_trace for os in by_label.values() for o in os]),
        "traceless_by_label": {label: sum(not o.leaves_trace for o in os) for label, os in by_label.items()},
    }


def _share(flags: list[bool]) -> float | None:
    return round(sum(flags) / len(flags), 3) if flags else None


def _median(values: list[float | None]) -> float | None:
    got = [v for v in values if v is not None]
    return round(statistics.median(got), 3) if got else None


class Bounds(TypedDict):
    """What keeps the commissioned detector from its figure: the faults the oracle sees that it misses, and where
    its false alarms come from."""

    missed_observable: dict[str, int]  # "label/profile/scale": faults seen by the oracle, not detected
    observable: dict[str, int]  # the same keys: faults seen by the oracle
    false_alarms_by_profile: dict[str, int]
    false_alarms_by_vehicle: dict[str, int]
    false_alarms_by_channel: dict[str, int]  # the test, and the channel with the largest share of MD²
    false_alarms_in_fault_runs: int  # before onset


def bounds(fault_out: list[Outcome], outcomes: list[Outcome]) -> Bounds:
    seen: dict[str, int] = {}
    missed: dict[str, int] = {}
    for o in fault_out:
        if o.observable is None:
            continue
        key = f"{o.case.label}/{o.case.pilot}/{o.case.scale:g}x"
        seen[key] = seen.get(key, 0) + 1
        if o.delay["chi2"] is None:
            missed[key] = missed.get(key, 0) + 1
    by_profile: dict[str, int] = {}
    by_vehicle: dict[str, int] = {}
    by_channel: dict[str, int] = {}
    for o in outcomes:
        for _, test, channel in o.alarms:
            by_profile[o.case.pilot] = by_profile.get(o.case.pilot, 0) + 1
            by_vehicle[str(o.case.vehicle_seed)] = by_vehicle.get(str(o.case.vehicle_seed), 0) + 1
            what = "hold" if test == "hold" else channel
            by_channel[what] = by_channel.get(what, 0) + 1
    return {"missed_observable": dict(sorted(missed.items())), "observable": dict(sorted(seen.items())),
            "false_alarms_by_profile": dict(sorted(by_profile.items())),
            "false_alarms_by_vehicle": dict(sorted(by_vehicle.items(), key=lambda kv: -kv[1])),
            "false_alarms_by_channel": dict(sorted(by_channel.items(), key=lambda kv: -kv[1])),
            "false_alarms_in_fault_runs": sum(len(o.alarms) for o in fault_out)}
