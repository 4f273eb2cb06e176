"""Choosing how a commissioned model is made, on development vehicles (`aura bench commission-dev`).

`aura bench detect --commissioned` takes 73 min and reports on seed 1000: it is the test, not the place to
choose. This flies a few vehicles of another seed block (the bench's own draw: `detect.pool_vehicles` and its
log seeds), commissions each once (`aura commission`'s function: the twin fitted once, then the model made again
under each `ModelPolicy` from the same logs), and scores every policy's detector on the same telemetry: nominal
runs of the profiles where false alarms were found (transit above all), and fault cases at the taxonomy's
smallest magnitudes (the bench's own cases of that seed, spread over the vehicles). Detection here is over every
case flown, not over the ones the oracle sees (that would fly each case twice); it compares the policies.
"""

import logging
import math
import tempfile
from collections import Counter
from pathlib import Path
from typing import Any, TypedDict

import msgspec

from aura.commission import FIT_SECONDS, MAX_EVALUATIONS, POLICY, commission, write
from aura.commission_model import ModelPolicy
from aura.common.pool import pool_map
from aura.common.profile import detector_settings, load_profile
from aura.lab.bench.commissioning import record_dives
from aura.pipeline import Scenario, pairs
from aura.services.detector.config import DetectorSettings
from aura.services.detector.detector import Detector
from aura.services.detector.model import load_model

DEV_SEED = 1007  # not the bench's 1000
# Nominal running per vehicle, by profile (s): transit held most of the false alarms on seed 1000.
NOMINAL_S = {"transit": 1200.0, "mission": 600.0, "yaw": 600.0}
# The policies of each development run (EVALUATION.md, "Commissioned models that know how little they saw").
RUN1: dict[str, ModelPolicy] = {
    "as made": ModelPolicy(),
    "fold floor": ModelPolicy(fold_floor=True),
    "prior 600": ModelPolicy(prior_samples=600.0, prior_narrows=True),
    "prior 3000": ModelPolicy(prior_samples=3000.0, prior_narrows=True),
    "fold floor, prior 600": ModelPolicy(prior_samples=600.0, prior_narrows=True, fold_floor=True),
    "across logs": ModelPolicy(across=True),
}
RUN2: dict[str, ModelPolicy] = {
    "as made": ModelPolicy(),
    "fold floor": ModelPolicy(fold_floor=True),
    "held-out share 0": ModelPolicy(exceed_share=0.0),
    "fold floor, share 0": ModelPolicy(fold_floor=True, exceed_share=0.0),
    "prior floor 3000": ModelPolicy(prior_samples=3000.0),
    "fold floor, prior floor 3000": ModelPolicy(fold_floor=True, prior_samples=3000.0),
}
# 10 min per profile: where the held-out part asks for widening, only there (EVALUATION.md, "A commissioned model
# widened where its held-out part asks").
RUN3: dict[str, ModelPolicy] = {
    "fold floor over the widening": ModelPolicy(fold_floor=True, fold_after_widening=True),
    "per regime": ModelPolicy(per_regime=True),
    "per regime, fold floor": ModelPolicy(per_regime=True, fold_floor=True),
    "per channel": ModelPolicy(per_regime=True, per_channel=True),
    "per channel, fold floor": ModelPolicy(per_regime=True, per_channel=True, fold_floor=True),
    "per channel x2": ModelPolicy(per_regime=True, per_channel=True, margin=2.0),
}
# The model bounded by what its autocorrelated samples are worth (aura.effective_n), against main's.
RUN4: dict[str, ModelPolicy] = {
    "fold floor over the widening": ModelPolicy(fold_floor=True, fold_after_widening=True),
    "bounded by the effective samples": ModelPolicy(fold_floor=True, fold_after_widening=True, effective=True),
}
POLICIES: dict[str, ModelPolicy] = {
    "as made": ModelPolicy(),
    "fold floor over the widening": ModelPolicy(fold_floor=True, fold_after_widening=True),
    "across logs": ModelPolicy(across=True),
}


class PolicyFigures(TypedDict):
    false_alarms: int
    nominal_hours: float
    false_alarms_per_hour: float
    by_profile: dict[str, int]
    by_channel: dict[str, int]
    faults: int
    detected: int
    median_delay_s: float | None
    widened: list[float]  # each vehicle's held-out widening under the policy (per regime: the largest)
    said: list[list[str]]  # each vehicle's commissioning lines on its widening


def _case_pairs(scenario: Scenario) -> list[Any]:
    return list(pairs(scenario))


def _score(pairs_: list[Any], folder: str, onset: float, horizon: float) -> tuple[list[str], float | None, float]:
    """One policy's detector on one run: the false alarms' top channels, the delay, the evaluated nominal s."""
    loaded = load_profile(folder)
    det = Detector(load_model(loaded.model), msgspec.convert(detector_settings(loaded), DetectorSettings))
    alarms: list[str] = []
    delay = None
    seconds = 0.0
    last = None
    for real, twin in pairs_:
        step = det.step(real, twin)
        if step.md2 is not None and real.t < onset and last is not None:
            seconds += real.t - last
        last = real.t
        if step.anomaly is None:
            continue
        if real.t < onset:
            alarms.append(max(step.anomaly.contributions.items(), key=lambda kv: kv[1], default=("", 0.0))[0])
        elif delay is None and real.t - onset <= horizon:
            delay = real.t - onset
    return alarms, delay, seconds


def vehicle_job(job: tuple[int, int, float, int, list[Any], dict[str, ModelPolicy], float]) -> dict[str, Any]:
    """One development vehicle: commissioned under every policy, then every run scored under each."""
    vehicle_seed, log_seed, seconds, evaluations, faults, policies, nominal_scale = job
    logging.getLogger("aura.telemetry").setLevel(logging.ERROR)
    out: dict[str, Any] = {"vehicle_seed": vehicle_seed, "runs": []}
    with tempfile.TemporaryDirectory(prefix="aura-dev-") as work:
        logs = record_dives(vehicle_seed, log_seed, work, seconds)
        folders: dict[str, str] = {}
        reuse = None
        widened: dict[str, float] = {}
        said: dict[str, list[str]] = {}
        replayed: list[Any] = []  # the logs against the fitted twin, replayed once for every policy
        for i, (name, policy) in enumerate(policies.items()):
            made = commission(logs, f"v{i}", fit_seconds=FIT_SECONDS, max_evaluations=evaluations,
                              command="aura bench commission-dev", reuse=reuse, model_policy=policy,
                              replayed=replayed if reuse is not None else None)
            folders[name] = str(write(made, Path(work) / f"v{i}").parent)
            widened[name] = made.profile.fit.widened
            said[name] = [line.strip() for line in made.lines if "widened" in line]
            if reuse is None:
                reuse = load_profile(folders[name])
        out["widened"] = widened
        out["said"] = said
        twin = load_profile(next(iter(folders.values()))).twin_settings()
        runs: list[tuple[str, Scenario, float]] = [
            (pilot, Scenario(pilot=pilot, seed=log_seed + 500 + k, vehicle_seed=vehicle_seed,
                             duration=s * nominal_scale, twin=twin), math.inf)
            for k, (pilot, s) in enumerate(NOMINAL_S.items())]
        runs += [(c.pilot, Scenario(pilot=c.pilot, faults=(c.spec,), fault_at=c.onset, seed=c.seed,
                                    duration=c.duration, vehicle_seed=vehicle_seed, twin=twin), c.onset)
                 for c in faults]
        for pilot, scenario, onset in runs:
            got = _case_pairs(scenario)
            scored = {name: _score(got, folder, onset, 30.0) for name, folder in folders.items()}
            out["runs"].append({"pilot": pilot, "fault": bool(scenario.faults),
                                "label": scenario.faults[0].split(":")[0] if scenario.faults else "nominal",
                                "scored": scored})
    return out


def summarise(done: list[dict[str, Any]], policies: dict[str, ModelPolicy]) -> dict[str, PolicyFigures]:
    import statistics

    out: dict[str, PolicyFigures] = {}
    for name in policies:
        alarms: Counter[str] = Counter()
        profiles: Counter[str] = Counter()
        hours = 0.0
        faults = detected = 0
        delays = []
        for vehicle in done:
            for run in vehicle["runs"]:
                got, delay, seconds = run["scored"][name]
                hours += seconds / 3600.0
                alarms.update(got)
                profiles[run["pilot"]] += len(got)
                if run["fault"]:
                    faults += 1
                    detected += delay is not None
                    if delay is not None:
                        delays.append(delay)
        count = sum(alarms.values())
        out[name] = {"false_alarms": count, "nominal_hours": round(hours, 2),
                     "false_alarms_per_hour": round(count / hours, 2) if hours else math.nan,
                     "by_profile": dict(profiles.most_common()), "by_channel": dict(alarms.most_common()),
                     "faults": faults, "detected": detected,
                     "median_delay_s": round(statistics.median(delays), 2) if delays else None,
                     "widened": [v["widened"][name] for v in done],
                     "said": [v["said"][name] for v in done]}
    return out


def run(vehicles: int, *, seed: int = DEV_SEED, faults_per_vehicle: int | None = None, seconds: float = 120.0,
        evaluations: int = MAX_EVALUATIONS, policies: dict[str, ModelPolicy] | None = None,
        nominal_scale: float = 1.0, workers: int = 2) -> dict[str, Any]:
    """The policies' figures on `vehicles` development vehicles of `seed` (never the bench's)."""
    from aura.lab.bench.detect import cases, pool_vehicles, seed_base

    if seed == 1000:
        raise ValueError("seed 1000 is the bench's: choose on another")
    chosen = policies or POLICIES
    base = seed_base(seed)
    first: dict[tuple[str, str], Any] = {}
    for c in cases(False, seed)[0]:  # one case of each label and profile, at the smallest magnitude
        if c.scale == 1.0:
            first.setdefault((c.label, c.pilot), c)
    faults = list(first.values())
    vehicle_seeds = pool_vehicles(False, seed)[:vehicles]
    jobs = [(v, base + 95_000 + 10 * i, seconds, evaluations, faults[i::vehicles][:faults_per_vehicle], chosen,
             nominal_scale)
            for i, v in enumerate(vehicle_seeds)]
    done = list(pool_map(vehicle_job, jobs, workers, "development vehicles: commissioned, then flown"))
    return {"seed": seed, "vehicles": vehicle_seeds, "seconds_per_profile": seconds,
            "policies": {k: v.name for k, v in chosen.items()}, "figures": summarise(done, chosen)}



def sitl(folder: Path, keep: Path, policies: dict[str, ModelPolicy] | None = None) -> dict[str, Any]:
    """The policies on the ArduSub SITL development recordings, as `aura bench logs` measures them (leave-one-out
    on the nominal dives; the agents not asked): each twin fitted once, kept in `keep`, the model made per policy."""
    from aura.commission import setup_for
    from aura.lab.bench.logs import bench_logs

    out: dict[str, Any] = {}
    for name, policy in (policies or POLICIES).items():
        def commissioner(logs: Any, basis: str, policy: ModelPolicy = policy) -> Any:
            return setup_for(logs, basis, keep=keep, model_policy=None if policy == POLICY else policy)

        c: dict[str, Any] = dict(bench_logs(folder, commissioner=commissioner, agents=False)["commissioned"])
        out[name] = {k: c[k] for k in ("false_alarms", "nominal_hours", "false_alarms_per_hour", "detected_share",
                                       "median_delay_s", "max_delay_s")}
        out[name]["runs"] = {r["run"]: [r["false_alarms"], r.get("detected"), r.get("delay_s")] for r in c["runs"]}
    return out


if __name__ == "__main__":
    import json
    import sys

    if sys.argv[1:2] == ["sitl"]:
        result = sitl(Path(sys.argv[2]), Path(sys.argv[3]), policies=globals()[sys.argv[4]] if sys.argv[4:] else None)
    else:
        result = run(int(sys.argv[1]) if len(sys.argv) > 1 else 2,
                     seconds=float(sys.argv[2]) if len(sys.argv) > 2 else 120.0,
                     policies=globals()[sys.argv[3]] if sys.argv[3:] else None)
    print(json.dumps(result, indent=1))
