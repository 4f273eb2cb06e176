"""`aura bench twin`: the twin's speed, its per-sample latency, and how well it predicts a vehicle it is not.

The "real" vehicle is the shared vehicle model with randomised parameters (hydrodynamics anywhere
between the two published Heavy sets, mass, buoyancy and thrust off: the sim-to-real gap) and
ArduSub-like sensor noise, flying the scripted mission; `LinkModel` turns it into the telemetry `aura
telemetry` publishes (10 Hz samples, every message at the 10 Hz AURA asks for, HEARTBEAT 1 Hz). The
twin flies the nominal parameter set on those samples, in pilot mode, with its default re-anchoring.

Figures:
- `real_time_factor`: simulated seconds per second of CPU the twin spends (one core: process time of
  the predict calls only; `real_time_factor_wall` is the same on the wall clock, which a shared machine
  slows). Physics at `physics_hz`, controller and hydrodynamic wrench at `control_hz`.
- `latency_p99_ms`: per sample in the service's handler (decode, predict, hand to the publisher), on
  the wall clock; `latency_cpu_p99_ms` counts only the CPU the handler's thread used, which is what
  the figure is on an unloaded core (on a shared machine the wall figure includes other processes'
  time slices).
- `nominal_residual_rms`: twin minus real, per channel, for each quarter of a 30-minute mission
  (re-anchoring samples left out), with `reanchors_per_min`.
- `servo_input_residual_rms`: the same in `servo` input mode (open loop on the real outputs).
- `fit`: `aura twin fit` on 2 minutes of the randomised vehicle's telemetry: the knobs it found, the
  net buoyancy and the surge speed a 20 N push gives (start, true, fitted), held-out cost before/after.
- `dead_thruster`: the reference fault (thruster 1 dead from `onset_s`), the residual RMS per channel
  after onset beside the same run's nominal RMS before it, and their ratio.
"""

import gc
import math
import time
from collections.abc import Iterator
from typing import TypedDict

import msgspec
import numpy as np
from rich.progress import Progress

from aura.common.bus import Message
from aura.common.channels import CHANNELS, wrap_angle
from aura.common.schemas import Telemetry, encode
from aura.common.vehicle import VehicleParams, load_params
from aura.services.twin.config import TwinSettings
from aura.services.twin.core import Twin
from aura.services.twin.fit import fit
from aura.services.twin.service import Handler
from aura.sim.faults import fault_spec
from aura.sim.link_model import LinkModel, requested_rates
from aura.sim.simulation import Simulation

REFERENCE_FAULT = fault_spec("thruster_failure", thruster=1)  # the dead thruster the twin is measured on
REPORTED = ("roll", "pitch", "yaw", "roll_rate", "pitch_rate", "yaw_rate", "depth", "climb", "vn", "ve", "vd",
            "servo1", "servo2", "servo3", "servo4", "servo5", "servo6")


def _stream(params: VehicleParams, seconds: float, seed: int, faults: tuple[str, ...] = (),
            fault_at: float = 0.0) -> Iterator[Telemetry]:
    sim = Simulation(params, pilot="mission", seed=seed, faults=faults, fault_at=fault_at)
    link = LinkModel(frame=params.frame, rates=requested_rates(10.0), publish_hz=10.0)
    for sample in sim.run(seconds):
        tel = link(sample)
        if tel is not None:
            yield tel


class Fitted(TypedDict):
    start: float
    true: float
    fitted: float


class FitFigures(TypedDict):
    log_s: float
    knobs: dict[str, float]
    net_buoyancy_n: Fitted
    surge_speed_at_20n: Fitted
    heldout_cost_before: float
    heldout_cost_after: float
    twin_runs: int


class DeadThrusterFigures(TypedDict):
    fault: str
    onset_s: float
    residual_rms: dict[str, float]
    nominal_rms_before_onset: dict[str, float]
    ratio: dict[str, float | None]  # None where the nominal residual is zero


class TwinFigures(TypedDict):
    """What `aura bench twin` measures (see the module's docstring)."""

    quick: bool
    seed: int
    vehicle: str
    real_vehicle: str
    input: str
    reanchor_policy: str
    physics_hz: int
    control_hz: int
    mission_s: float
    samples: int
    real_time_factor: float
    real_time_factor_wall: float
    latency_p50_ms: float
    latency_p99_ms: float
    latency_cpu_p99_ms: float
    nominal_residual_rms: dict[str, list[float]]  # per channel, one per quarter of the mission
    nominal_growth_q4_over_q1: dict[str, float | None]
    reanchors_per_min: float
    reanchors: dict[str, int]
    servo_input_residual_rms: dict[str, float]
    servo_input_s: float
    fit: FitFigures
    dead_thruster: DeadThrusterFigures


def _diff(name: str, twin: float, real: float) -> float:
    d = twin - real
    return wrap_angle(d) if CHANNELS[name].angle else d


def _terminal(p: VehicleParams, axis: int, force: float) -> float:
    """The speed a steady `force` gives along `axis` (thrust scaled as the vehicle's)."""
    lin, quad, f = p.linear_damping[axis], p.quadratic_damping[axis], force * p.thrust_scale
    return (-lin + math.sqrt(lin * lin + 4.0 * quad * f)) / (2.0 * quad) if quad > 0 else f / lin


def _rms(xs: list[float]) -> float:
    return math.sqrt(sum(x * x for x in xs) / len(xs)) if xs else math.nan


def run(quick: bool, seed: int) -> TwinFigures:
    base = load_params("bluerov2")
    real = base.randomised(np.random.default_rng(seed))
    settings = TwinSettings()
    mission_s = 120.0 if quick else 1800.0
    fault_s, onset = (60.0, 30.0) if quick else (300.0, 120.0)
    servo_s = 60.0 if quick else 600.0

    with Progress(transient=True) as progress:
        # Nominal: one long mission, the twin timed on CPU and on the wall, residuals by quarter.
        twin = Twin(base, settings)
        quarters: list[dict[str, list[float]]] = [{} for _ in range(4)]
        task = progress.add_task("twin on a nominal mission", total=round(mission_s * 10))
        cpu = wall = 0.0
        first = last = 0.0
        payloads: list[bytes] = []  # the first samples again, as bytes, for the latency below
        count = 0
        for i, s in enumerate(_stream(real, mission_s, seed)):
            count += 1
            first, last = (s.t if i == 0 else first), s.t
            if len(payloads) < (3000 if quick else 20000):
                payloads.append(encode(s))
            c0, w0 = time.process_time(), time.perf_counter()
            pred = twin.predict(s)
            cpu += time.process_time() - c0
            wall += time.perf_counter() - w0
            if i % 500 == 0:
                progress.update(task, completed=i)
            if pred is None or pred.reanchored:
                continue
            q = quarters[min(3, int(4 * s.t / mission_s))]
            for name in REPORTED:
                observed, predicted = s.get(name), pred.get(name)
                if observed is not None and predicted is not None:
                    q.setdefault(name, []).append(_diff(name, predicted, observed))
        simulated = last - first
        reanchors = twin.reanchors
        stats = dict(twin.stats)

        # Latency in the service's handler: bytes in, a twin sample handed to the publisher.
        out: list[Telemetry] = []
        handler = Handler(Twin(base, settings), out.append)
        # What the bench itself keeps alive is not the service's: keep the collector off it.
        gc.collect()
        gc.freeze()
        task = progress.add_task("service handler latency", total=len(payloads))
        cpu_latencies = []
        for i, data in enumerate(payloads):
            c0 = time.thread_time()
            handler(Message("real", "aura/telemetry/real", data))
            cpu_latencies.append(time.thread_time() - c0)
            if i % 500 == 0:
                progress.update(task, completed=i)
        latencies = np.array(handler.latencies) * 1000.0
        gc.unfreeze()
        out.clear()

        # The reference fault: thruster 1 dead from `onset`.
        fault_twin = Twin(base, settings)
        before: dict[str, list[float]] = {}
        after: dict[str, list[float]] = {}
        task = progress.add_task("dead thruster", total=None)
        for s in _stream(real, fault_s, seed + 1, (REFERENCE_FAULT,), onset):
            pred = fault_twin.predict(s)
            if pred is None or pred.reanchored:
                continue
            bucket = after if s.t >= onset + 2.0 else (before if s.t < onset else None)
            if bucket is None:
                continue
            for name in REPORTED:
                observed, predicted = s.get(name), pred.get(name)
                if observed is not None and predicted is not None:
                    bucket.setdefault(name, []).append(_diff(name, predicted, observed))
        progress.update(task, completed=1, total=1)

        # The open-loop input mode on the same vehicle: the real servo outputs drive the twin.
        servo_twin = Twin(base, msgspec.structs.replace(settings, input="servo"))
        servo_res: dict[str, list[float]] = {}
        task = progress.add_task("servo input", total=None)
        for s in _stream(real, servo_s, seed + 2):
            pred = servo_twin.predict(s)
            if pred is None or pred.reanchored:
                continue
            for name in REPORTED:
                observed, predicted = s.get(name), pred.get(name)
                if observed is not None and predicted is not None:
                    servo_res.setdefault(name, []).append(_diff(name, predicted, observed))
        progress.update(task, completed=1, total=1)

        # `aura twin fit` on the randomised vehicle's telemetry: what it recovers, held-out error.
        task = progress.add_task("fit", total=None)
        fit_s = 40.0 if quick else 120.0
        knobs = ["buoyancy", "damping_surge"] if quick else [
            "buoyancy", "thrust", "damping_surge", "damping_sway", "damping_heave", "damping_yaw"]
        report = fit([list(_stream(real, fit_s, seed + 3))], base, knobs=knobs)
        progress.update(task, completed=1, total=1)

    nominal = {name: [round(_rms(q.get(name, [])), 5) for q in quarters] for name in REPORTED}
    fault_rms = {name: round(_rms(after.get(name, [])), 5) for name in REPORTED}
    fault_nominal = {name: round(_rms(before.get(name, [])), 5) for name in REPORTED}
    return {
        "quick": quick,
        "seed": seed,
        "vehicle": base.name,
        "real_vehicle": "bluerov2 randomised (hydrodynamics between the Heavy sets, mass, buoyancy, thrust)",
        "input": settings.input,
        "reanchor_policy": twin.policy,
        "physics_hz": round(1.0 / settings.physics_dt),
        "control_hz": round(1.0 / (settings.physics_dt * settings.substeps)),
        "mission_s": mission_s,
        "samples": count,
        "real_time_factor": round(simulated / cpu, 1),
        "real_time_factor_wall": round(simulated / wall, 1),
        "latency_p50_ms": round(float(np.percentile(latencies, 50)), 3),
        "latency_p99_ms": round(float(np.percentile(latencies, 99)), 3),
        "latency_cpu_p99_ms": round(float(np.percentile(np.array(cpu_latencies) * 1000.0, 99)), 3),
        "nominal_residual_rms": nominal,
        "nominal_growth_q4_over_q1": {
            n: round(v[3] / v[0], 2) if v[0] > 0 else None for n, v in nominal.items()
        },
        "reanchors_per_min": round(60.0 * reanchors / simulated, 2),
        "reanchors": {k.removeprefix("reanchor:"): v for k, v in stats.items() if k.startswith("reanchor:")},
        "servo_input_residual_rms": {name: round(_rms(v), 5) for name, v in sorted(servo_res.items())},
        "servo_input_s": servo_s,
        "fit": {
            "log_s": fit_s,
            "knobs": {k: round(v, 4) for k, v in report.knobs.items()},
            "net_buoyancy_n": {"start": round(base.net_buoyancy, 3), "true": round(real.net_buoyancy, 3),
                               "fitted": round(report.params.net_buoyancy, 3)},
            "surge_speed_at_20n": {"start": round(_terminal(base, 0, 20.0), 3),
                                   "true": round(_terminal(real, 0, 20.0), 3),
                                   "fitted": round(_terminal(report.params, 0, 20.0), 3)},
            "heldout_cost_before": round(report.cost_before, 4),
            "heldout_cost_after": round(report.cost_after, 4),
            "twin_runs": report.evaluations,
        },
        "dead_thruster": {
            "fault": REFERENCE_FAULT,
            "onset_s": onset,
            "residual_rms": fault_rms,
            "nominal_rms_before_onset": fault_nominal,
            "ratio": {n: round(fault_rms[n] / fault_nominal[n], 2) if fault_nominal[n] > 0 else None
                      for n in REPORTED},
        },
    }
