"""An in-process pipeline: simulated vehicle → telemetry → twin, yielding (real, twin) Telemetry pairs.

No socket and no bus: calibration, `aura bench detect`, the demo and the paper's bench all drive the
same parts the services run. The real side is either real MAVLink (the simulator's messages through
the telemetry service's Assembler, `link="mavlink"`) or the vehicle model's link model (`link="model"`: the
same messages at the rates the telemetry service asks for, without encoding them), both at the telemetry's
publish rate.

    for real, twin in pairs(Scenario(pilot="yaw", faults=("thruster_failure:thruster=1",), fault_at=30)):
        ...

The scenario knows the truth (`Scenario.onset`); a detector fed from here never sees it.
"""

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import msgspec
import numpy as np
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from aura.common.schemas import Telemetry
from aura.common.vehicle import load_params
from aura.services.telemetry.assembler import Assembler
from aura.services.telemetry.config import TelemetrySettings
from aura.services.telemetry.joining import stream_requests
from aura.services.twin.config import TwinSettings
from aura.services.twin.core import Twin
from aura.services.twin.fit import FitReport, fit
from aura.sim.link_model import LinkModel, requested_rates
from aura.sim.pilot import PROFILES
from aura.sim.sensors import Noise
from aura.sim.simulation import Simulation
from aura.sim.vehicle_link import VehicleLink

Link = Literal["mavlink", "model"]


@dataclass(frozen=True)
class Scenario:
    """One simulated run. `randomise` makes the vehicle differ from the twin's model as reality does."""

    params: str = "bluerov2"
    pilot: str = "mission"
    faults: tuple[str, ...] = ()
    fault_at: float = 0.0
    seed: int = 0
    # The vehicle's own draw (its parameters, noise, start): None takes `seed`. Another run of the same vehicle
    # shares it and differs in `seed`.
    vehicle_seed: int | None = None
    duration: float = 60.0
    randomise: bool = True
    noise_scale: tuple[float, float] = (0.7, 1.3)  # each run's sensor noise, drawn in this range
    link: Link = "mavlink"
    publish_hz: float = 10.0
    vehicle: str = "rov1"
    twin: dict[str, Any] = field(default_factory=dict)  # TwinSettings overrides
    telemetry: dict[str, Any] = field(default_factory=dict)  # TelemetrySettings overrides (either link)

    @property
    def onset(self) -> float | None:
        """When the injected fault starts (vehicle time, s), or None for a nominal run."""
        return self.fault_at if self.faults else None

    def with_(self, **changes: Any) -> "Scenario":
        return replace(self, **changes)

    def on_commissioned(self, vehicle_seed: int, twin_params: str) -> "Scenario":
        """This run on the vehicle `vehicle_seed` draws, against a twin with the parameter file fitted to it."""
        return replace(self, vehicle_seed=vehicle_seed, twin={**self.twin, "params": twin_params})


def twin_settings(scenario: Scenario) -> TwinSettings:
    return msgspec.convert({"params": scenario.params, **scenario.twin}, TwinSettings)


def twin_setup(scenario: Scenario) -> tuple[str, str, str]:
    """(frame, twin mode, re-anchoring policy) of the twin a scenario runs: what a model is made for."""
    settings = twin_settings(scenario)
    params = load_params(settings.params)
    twin = Twin(params, settings)
    return params.frame, settings.input, twin.policy


def _simulation(scenario: Scenario) -> Simulation:
    rng = np.random.default_rng([scenario.seed if scenario.vehicle_seed is None else scenario.vehicle_seed, 0xA0])
    base = load_params(scenario.params)
    params = base.randomised(rng) if scenario.randomise else base
    lo, hi = scenario.noise_scale
    k = float(rng.uniform(lo, hi)) if scenario.randomise else 1.0
    default = Noise()
    noise = Noise(*(getattr(default, f) * k for f in default.__dataclass_fields__))
    return Simulation(
        params, pilot=scenario.pilot, faults=scenario.faults, fault_at=scenario.fault_at, seed=scenario.seed,
        noise=noise, initial_depth=float(rng.uniform(3.0, 30.0)), initial_yaw=float(rng.uniform(-math.pi, math.pi)),
    )  # fmt: skip


def _telemetry_settings(scenario: Scenario) -> TelemetrySettings:
    """The telemetry service's settings this scenario's link runs with (its publish rate, its overrides)."""
    return msgspec.convert({"rate": scenario.publish_hz, **scenario.telemetry}, TelemetrySettings)


def _real_model(scenario: Scenario, sim: Simulation) -> Iterator[Telemetry]:
    """The same messages as the MAVLink path carries (at the rates the telemetry service asks for on joining),
    without encoding them."""
    settings = _telemetry_settings(scenario)
    link = LinkModel(frame=sim.params.frame, vehicle=scenario.vehicle, rates=requested_rates(settings.stream_rate),
                     publish_hz=scenario.publish_hz)
    for _ in range(round(scenario.duration / sim.dt)):
        out = link(sim.step())
        if out is not None:
            yield out


def _joined_link(sim: Simulation, settings: TelemetrySettings) -> VehicleLink:
    """The simulator's MAVLink link with AURA joined as the telemetry service joins (its stream-rate requests)."""
    vlink = VehicleLink(sim)
    for request in stream_requests(settings, vlink.system_id, vlink.component_id):
        vlink.handle(request)
    return vlink


def _real_mavlink(scenario: Scenario, sim: Simulation) -> Iterator[Telemetry]:
    """The simulator's MAVLink bytes, parsed as a ground station would, through the telemetry Assembler.

    AURA joins the link as the telemetry service does (its stream-rate requests first), and the
    Assembler publishes on its own ticks of vehicle time. The simulation clock stands in for wall time.
    """
    settings = _telemetry_settings(scenario)
    vlink = _joined_link(sim, settings)
    assembler = Assembler(settings, vehicle=scenario.vehicle)
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    for _ in range(round(scenario.duration / sim.dt)):
        wall = sim.t
        for msg in vlink.step():
            for parsed in parser.parse_buffer(vlink.encode(msg)) or ():
                assembler.feed(parsed, wall)
        yield from assembler.samples()


def real_samples(scenario: Scenario) -> Iterator[Telemetry]:
    sim = _simulation(scenario)
    if scenario.link == "mavlink":
        return _real_mavlink(scenario, sim)
    return _real_model(scenario, sim)


def record_tlog(scenario: Scenario, path: str | Path, epoch: float = 0.0) -> None:
    """The scenario's vehicle recorded as a ground station's .tlog, AURA's link joined (its stream rates asked for)
    first: a simulated log `aura commission` takes as it takes a real one."""
    from aura.sim.run import record

    vlink = _joined_link(_simulation(scenario), _telemetry_settings(scenario))
    record(vlink, Path(path), scenario.duration, epoch)


def pairs(scenario: Scenario) -> Iterator[tuple[Telemetry, Telemetry]]:
    """The scenario's (real, twin) pairs on the same `t`, at the telemetry's publish rate."""
    settings = twin_settings(scenario)
    twin = Twin(load_params(settings.params), settings)
    for real in real_samples(scenario):
        predicted = twin.predict(real)
        if predicted is not None:
            yield real, predicted


# Commissioning, as a team commissions its own vehicle: nominal running per pilot profile (s), then the
# twin's damping fitted to those logs (`aura twin fit --knobs`). Speed and turn rate at a command fix each
# axis's damping for the twin's thrust; fitting the thrust too only trades it against the damping (it
# runs to its bound), so it stays as published.
COMMISSION_S = 120.0
COMMISSION_KNOBS = ("damping_surge", "damping_sway", "damping_heave", "damping_yaw")
COMMISSION_EVALUATIONS = 60


def commission(vehicle_seed: int, log_seed: int, folder: str | Path, seconds: float = COMMISSION_S,
               params: str = "bluerov2") -> tuple[FitReport, str]:
    """The twin fitted to a simulated vehicle's nominal running, one run of each pilot profile: the FitReport,
    and the fitted set saved as `folder`/vehicle_<vehicle_seed>.toml (for `Scenario.on_commissioned`).

    Run j flies seed `log_seed + j` on the vehicle `vehicle_seed` draws."""
    logs = [list(real_samples(Scenario(params=params, pilot=pilot, seed=log_seed + j, vehicle_seed=vehicle_seed,
                                       duration=seconds)))
            for j, pilot in enumerate(PROFILES)]
    report = fit(logs, load_params(params), knobs=COMMISSION_KNOBS, max_evaluations=COMMISSION_EVALUATIONS)
    path = Path(folder) / f"vehicle_{vehicle_seed}.toml"
    report.params.save(path)
    return report, str(path)


def replay(path: str, *, params: str = "bluerov2", twin: dict[str, Any] | None = None,
           publish_hz: float = 10.0, on_message: Callable[[Any], None] | None = None,
           ) -> Iterator[tuple[Telemetry, Telemetry]]:
    """A recorded `.tlog` through the telemetry Assembler and the twin, as (real, twin) pairs.

    The log is read as `aura telemetry` reads one (pymavlink, robust parsing: corrupt or truncated
    bytes are skipped), at full speed; samples come on the Assembler's ticks of vehicle time.
    `on_message` sees every message read (a bench maps the log's own clock to vehicle time with it).
    """
    settings = msgspec.convert({"params": params, **(twin or {})}, TwinSettings)
    model = Twin(load_params(settings.params), settings)
    assembler = Assembler(msgspec.convert({"rate": publish_hz, "mavlink": path}, TelemetrySettings))
    mavutil.set_dialect("ardupilotmega")
    log = mavutil.mavlogfile(path, robust_parsing=True)
    try:
        while True:
            msg = log.recv_match(blocking=False)
            if msg is None:
                break
            if on_message is not None:
                on_message(msg)
            assembler.feed(msg, float(getattr(msg, "_timestamp", 0.0)))
            for real in assembler.samples():
                predicted = model.predict(real)
                if predicted is not None:
                    yield real, predicted
    finally:
        log.close()
