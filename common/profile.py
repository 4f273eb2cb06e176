"""A vehicle profile: what commissioning learnt about one vehicle, loaded by name by every service.

`aura commission LOG...` writes it as one folder, `<vehicles dir>/NAME/`:

- `profile.json` (`aura.vehicle/1`): the name and frame, how the twin is driven (`[twin]` settings it
  overrides), the battery current sensor's offset and scale against the T200 table (or none when the logs
  could not tell), the provenance (logs, command, time) and the fit report (each knob with its standard
  error, the knobs at a bound or ill-determined, the held-out check, the manoeuvres seen and still needed);
- `twin.toml`: the twin's fitted parameters (`[twin] params` reads it as any parameter file);
- `normative.json`: the detector's model, made from the logs' own residuals against that twin.

`--vehicle NAME` (or `[vehicle] profile`) names a profile in `[vehicle] dir`, or gives its folder's path.
"""

from pathlib import Path
from typing import Any

import msgspec

FORMAT = "aura.vehicle/1"
PROFILE_FILE = "profile.json"
TWIN_FILE = "twin.toml"
MODEL_FILE = "normative.json"
DEFAULT_DIR = "/var/lib/aura/vehicles"


class ProfileError(ValueError):
    """A profile that cannot be found or read."""


class VehicleSettings(msgspec.Struct, kw_only=True, forbid_unknown_fields=True):
    """`[vehicle]`: the commissioned profile the services load (None: the shipped twin and model)."""

    profile: str | None = None
    dir: str = DEFAULT_DIR


class CurrentSensor(msgspec.Struct, kw_only=True):
    """The battery current as the vehicle reports it, against the T200 table's draw of its outputs:
    reported = offset_a + scale * table. Learnt from nominal logs; a profile without it leaves the draw cues out."""

    offset_a: float
    scale: float
    rms_a: float  # the fit's residual spread
    samples: int


class Knob(msgspec.Struct, kw_only=True):
    value: float
    std: float
    unit: str
    at_bound: bool = False
    determined: bool = True


class FitSummary(msgspec.Struct, kw_only=True):
    knobs: dict[str, Knob] = {}
    notes: list[str] = []
    holdout_rms_before: dict[str, float] = {}
    holdout_rms_after: dict[str, float] = {}
    # The detector on the held-out part of the logs: its samples, how many exceeded the threshold, events raised.
    holdout_samples: int = 0
    holdout_exceed_share: float = 0.0
    holdout_events: int = 0
    holdout_minutes: float = 0.0
    # Minutes armed and submerged of each manoeuvre, and what the vehicle should still fly.
    coverage_min: dict[str, float] = {}
    needs: list[str] = []
    # The detector's model was widened by this factor in variance until the held-out part raised no event.
    widened: float = 1.0
    holdout_events_unwidened: int = 0
    # Each log held out of a model made from the others (aura.crosscheck): the widening each needed (None: more than
    # any tried), and the largest of them; empty with one log.
    across_logs: dict[str, float | None] = {}
    across_logs_widened: float | None = None
    # Per regime, what each channel's autocorrelated residuals were worth in independent samples (aura.effective_n).
    effective_samples: dict[str, dict[str, float]] = {}
    version: int = 1  # of the commissioning that made it


class Provenance(msgspec.Struct, kw_only=True):
    logs: list[str] = []
    command: str = ""
    created: str = ""
    aura_version: str = ""
    base_params: str = ""


class VehicleProfile(msgspec.Struct, kw_only=True, forbid_unknown_fields=True):
    format: str = FORMAT
    name: str
    frame: str
    twin: dict[str, Any] = {}  # [twin] settings the profile sets (its drive above all)
    current: CurrentSensor | None = None
    provenance: Provenance = msgspec.field(default_factory=Provenance)
    fit: FitSummary = msgspec.field(default_factory=FitSummary)


class Loaded(msgspec.Struct, kw_only=True):
    """A profile as read, with the paths of its twin parameters and detector model."""

    folder: str
    profile: VehicleProfile
    twin_params: str
    model: str

    def twin_settings(self) -> dict[str, Any]:
        """The `[twin]` settings this profile makes: its parameters and drive."""
        # A commissioned twin flies on its own attitude (deploy/aura.toml follows the vehicle's until then).
        return {"follow": [], **self.profile.twin, "params": self.twin_params}


def resolve(name: str, folder: str | Path = DEFAULT_DIR) -> Path:
    """The profile's folder: `name` as a path if it is one, else `folder`/`name`."""
    as_path = Path(name)
    if (as_path / PROFILE_FILE).is_file():
        return as_path
    candidate = Path(folder) / name
    if (candidate / PROFILE_FILE).is_file():
        return candidate
    raise ProfileError(f"no vehicle profile {name!r} (looked for {as_path / PROFILE_FILE} and "
                       f"{candidate / PROFILE_FILE}); make one with `aura commission`")


def load_profile(name: str, folder: str | Path = DEFAULT_DIR) -> Loaded:
    where = resolve(name, folder)
    try:
        profile = msgspec.json.decode((where / PROFILE_FILE).read_bytes(), type=VehicleProfile)
    except (OSError, msgspec.DecodeError, msgspec.ValidationError) as exc:
        raise ProfileError(f"{where / PROFILE_FILE} is not a usable vehicle profile: {exc}") from None
    if profile.format != FORMAT:
        raise ProfileError(f"{where / PROFILE_FILE}: not a {FORMAT} profile ({profile.format!r})")
    for part in (TWIN_FILE, MODEL_FILE):
        if not (where / part).is_file():
            raise ProfileError(f"vehicle profile {where} lacks its {part}")
    return Loaded(folder=str(where), profile=profile, twin_params=str(where / TWIN_FILE), model=str(where / MODEL_FILE))


def save_profile(folder: str | Path, profile: VehicleProfile) -> Path:
    target = Path(folder)
    target.mkdir(parents=True, exist_ok=True)
    path = target / PROFILE_FILE
    tmp = path.with_suffix(".json.tmp")
    tmp.write_bytes(msgspec.json.format(msgspec.json.encode(profile), indent=1) + b"\n")
    tmp.replace(path)
    return path


def from_settings(settings: VehicleSettings, override: str | None = None) -> Loaded | None:
    """The profile a service runs with: `--vehicle` first, then `[vehicle] profile`; None without one."""
    name = override or settings.profile
    return load_profile(name, settings.dir) if name else None


def detector_settings(loaded: Loaded) -> dict[str, Any]:
    """The `[detector]` settings a profile makes: its model, commissioned, and its current sensor (or no draw cues)."""
    current = loaded.profile.current
    out: dict[str, Any] = {"model": loaded.model, "frame": loaded.profile.frame, "commissioned": True,
                           "draw": current is not None, "leave_out": []}
    if current is not None and current.scale > 0:
        out["current_scale"] = current.scale
    return out


def for_service(config: str | Path | None, vehicle: str | None) -> Loaded | None:
    """The profile a service's entry point runs with (`--vehicle`, else the config's `[vehicle] profile`)."""
    from aura.common.config import load_section

    return from_settings(load_section("vehicle", VehicleSettings, file=config), vehicle)
