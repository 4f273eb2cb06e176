"""A simulated vehicle commissioned as a team commissions a real one: `aura commission` on its own nominal dives.

The vehicle (`Scenario.vehicle_seed`) is flown through every pilot profile and a strafing dive with nothing
wrong, each flight recorded as a ground station's .tlog of AURA's link; `aura.commission.commission` (what
`aura commission LOG...` runs) then identifies its twin, models the detector's residuals on the logs' own
residuals against that twin, checks both on the logs' held-out part and writes the vehicle profile, which the
bench loads by its folder as a service loads it by name (`common.profile.load_profile`). Nothing of the
simulator's truth enters: only the logs.
"""

import logging
import tempfile
from functools import cache
from pathlib import Path
from typing import Any, TypedDict

import msgspec

from aura.commission import FIT_SECONDS, MAX_EVALUATIONS, commission, short_of, write
from aura.common.profile import Loaded, detector_settings, load_profile
from aura.pipeline import Scenario, record_tlog
from aura.services.detector.config import DetectorSettings
from aura.services.detector.model import NormativeModel, load_model
from aura.sim.pilot import COMMISSIONING_PROFILES

COMMAND = "aura bench detect --commissioned"


class Commissioned(TypedDict):
    """What one vehicle's commissioning said (its profile's fit report, abridged)."""

    vehicle_seed: int
    profile: str  # the profile's folder
    knobs: dict[str, float]
    at_bound: list[str]
    ill_determined: list[str]
    widened: float
    holdout_events_unwidened: int
    holdout_events: int
    holdout_minutes: float
    short_of: list[str]  # the manoeuvres it saw for fewer minutes than `aura commission` asks


def record_dives(vehicle_seed: int, log_seed: int, folder: str | Path, seconds: float) -> list[Path]:
    """`seconds` of nominal running of every profile, and of the strafing dive `aura commission` asks for, on the
    vehicle `vehicle_seed` draws (flight j on seed `log_seed + j`), each a .tlog in `folder`."""
    logs = []
    for j, pilot in enumerate(COMMISSIONING_PROFILES):
        path = Path(folder) / f"{pilot}.tlog"
        record_tlog(Scenario(pilot=pilot, seed=log_seed + j, vehicle_seed=vehicle_seed, duration=seconds), path)
        logs.append(path)
    return logs


def commission_vehicle(vehicle_seed: int, log_seed: int, folder: str | Path, seconds: float, *,
                       quick: bool = False) -> Commissioned:
    """Record `seconds` of nominal running of every profile on the vehicle `vehicle_seed` draws (flight j on seed
    `log_seed + j`), commission it on those logs alone and write its profile as `folder`/vehicle_<seed>."""
    logging.getLogger("aura.telemetry").setLevel(logging.ERROR)
    name = f"vehicle_{vehicle_seed}"
    with tempfile.TemporaryDirectory(prefix="aura-dives-") as dives:
        logs = record_dives(vehicle_seed, log_seed, dives, seconds)
        made = commission(logs, name, fit_seconds=60.0 if quick else FIT_SECONDS,
                          max_evaluations=10 if quick else MAX_EVALUATIONS, command=COMMAND)
    where = write(made, Path(folder) / name).parent
    f = made.profile.fit
    return {"vehicle_seed": vehicle_seed, "profile": str(where),
            "knobs": {k: v.value for k, v in f.knobs.items()},
            "at_bound": [k for k, v in f.knobs.items() if v.at_bound],
            "ill_determined": [k for k, v in f.knobs.items() if not v.determined and not v.at_bound],
            "widened": f.widened, "holdout_events_unwidened": f.holdout_events_unwidened,
            "holdout_events": f.holdout_events, "holdout_minutes": f.holdout_minutes,
            "short_of": sorted(short_of(f.coverage_min))}


@cache
def loaded(profile: str) -> Loaded:
    return load_profile(profile)


@cache
def profile_model(profile: str) -> NormativeModel:
    """The detector's model the profile holds (read once per process)."""
    return load_model(loaded(profile).model)


def profile_settings(profile: str) -> DetectorSettings:
    """The `[detector]` settings a service runs with on this profile."""
    return msgspec.convert(detector_settings(loaded(profile)), DetectorSettings)


def twin_overrides(profile: str) -> dict[str, Any]:
    """The `[twin]` settings the profile makes (its fitted parameters and its drive)."""
    return loaded(profile).twin_settings()
