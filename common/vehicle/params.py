"""Vehicle parameter sets: TOML files chosen by name (or path), frozen and typed once loaded."""

import math
import tomllib
from dataclasses import dataclass, fields, replace
from importlib.resources import files
from pathlib import Path
from typing import Any

import numpy as np

from aura.common.vehicle.mixer import FRAMES

Vec3 = tuple[float, float, float]
Vec6 = tuple[float, float, float, float, float, float]

GRAVITY = 9.80665
BUILTIN_SETS = ("bluerov2", "heavy_vonbenzon2022", "heavy_wu2018")
# The two published Heavy sets bound the sim-to-real gap of the hydrodynamics.
_HYDRO_FIELDS = ("added_mass", "linear_damping", "quadratic_damping")


@dataclass(frozen=True)
class VehicleParams:
    """One vehicle: rigid body, hydrostatics, hydrodynamics (FRD body frame, SI) and thrusters."""

    name: str
    frame: str
    mass: float
    buoyancy: float  # N, rho g V
    cog: Vec3  # centre of gravity in the body frame (m)
    cob: Vec3  # centre of buoyancy in the body frame (m)
    inertia: Vec3  # Ixx, Iyy, Izz about the CoG (kg m^2)
    added_mass: Vec6  # Xu', Yv', Zw', Kp', Mq', Nr'
    linear_damping: Vec6
    quadratic_damping: Vec6
    thruster_position: tuple[Vec3, ...]
    thruster_axis: tuple[Vec3, ...]
    thrust_scale: float = 1.0  # multiplies the T200 table (the unit's spread, props, fouling)
    description: str = ""
    # ArduSub's MOT_n_DIRECTION (+1 or -1 per motor; empty: all +1). A reversed motor's servo output is
    # mirrored about 1500 µs and its propeller pushes the other way, so the vehicle moves the same.
    motor_direction: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        if self.frame not in FRAMES:
            raise ValueError(f"frame {self.frame!r} unknown; valid: {', '.join(FRAMES)}")
        n = len(FRAMES[self.frame])
        if len(self.thruster_position) != n or len(self.thruster_axis) != n:
            raise ValueError(f"frame {self.frame} needs {n} thrusters in {self.name}")
        if self.motor_direction and (
            len(self.motor_direction) != n or any(d not in (-1.0, 1.0) for d in self.motor_direction)
        ):
            raise ValueError(f"{self.name}: motor_direction needs {n} values, each 1 or -1")
        if self.mass <= 0 or self.buoyancy < 0 or min(self.inertia) <= 0:
            raise ValueError(f"{self.name}: mass and inertia must be positive, buoyancy non-negative")

    @property
    def n_thrusters(self) -> int:
        return len(self.thruster_position)

    @property
    def directions(self) -> tuple[float, ...]:
        """MOT_n_DIRECTION of every motor (+1 where not given)."""
        return self.motor_direction or (1.0,) * self.n_thrusters

    @property
    def net_buoyancy(self) -> float:
        """Buoyancy minus weight, N (positive floats up)."""
        return self.buoyancy - self.mass * GRAVITY

    def randomised(
        self,
        rng: np.random.Generator,
        *,
        mass_frac: float = 0.03,
        buoyancy_frac: float = 0.005,
        thrust_frac: float = 0.10,
    ) -> "VehicleParams":
        """The same vehicle as reality differs from its model: hydrodynamics anywhere between the two
        published Heavy sets (one interpolation factor per coefficient), mass a few percent off, net
        buoyancy within buoyancy_frac of the displacement, and thrust up to thrust_frac off."""
        a, b = load_params(BUILTIN_SETS[1]), load_params(BUILTIN_SETS[2])
        hydro: dict[str, Any] = {}
        for name in _HYDRO_FIELDS:
            lo, hi = np.asarray(getattr(a, name)), np.asarray(getattr(b, name))
            w = rng.uniform(0.0, 1.0, size=6)
            hydro[name] = _vec(lo + w * (hi - lo))
        mass = self.mass * (1.0 + rng.uniform(-mass_frac, mass_frac))
        # Keep the vehicle's trim (net buoyancy) close: a ballasted vehicle is near neutral.
        buoyancy = mass * GRAVITY + self.net_buoyancy + self.buoyancy * rng.uniform(-buoyancy_frac, buoyancy_frac)
        inertia = tuple(i * mass / self.mass for i in self.inertia)
        return replace(
            self,
            name=f"{self.name}~randomised",
            mass=float(mass),
            buoyancy=float(buoyancy),
            inertia=_vec(inertia),
            thrust_scale=float(self.thrust_scale * (1.0 + rng.uniform(-thrust_frac, thrust_frac))),
            **hydro,
        )

    def to_toml(self) -> str:
        """The TOML text that load_params reads back to an equal VehicleParams."""
        lines = [f"# AURA vehicle parameters: {self.description or self.name}"]
        for f in fields(self):
            lines.append(f"{f.name} = {_toml_value(getattr(self, f.name))}")
        return "\n".join(lines) + "\n"

    def save(self, path: str | Path) -> None:
        Path(path).write_text(self.to_toml(), encoding="utf-8")


def _vec(x: Any) -> Any:
    return tuple(float(v) for v in x)


def _toml_value(v: Any) -> str:
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, float) and not math.isfinite(v):
        raise ValueError("vehicle parameters must be finite")
    return repr(float(v))


def load_params(name_or_path: str | Path) -> VehicleParams:
    """A built-in set by name (see BUILTIN_SETS) or a TOML file by path (e.g. from `aura twin fit`)."""
    text: str
    path = Path(name_or_path)
    if str(name_or_path) in BUILTIN_SETS:
        text = (files("aura.common") / "data" / "vehicles" / f"{name_or_path}.toml").read_text("utf-8")
    elif path.suffix == ".toml" and path.is_file():
        text = path.read_text(encoding="utf-8")
    else:
        raise ValueError(
            f"vehicle parameter set {str(name_or_path)!r} is neither a built-in set "
            f"({', '.join(BUILTIN_SETS)}) nor a .toml file"
        )
    try:
        raw = tomllib.loads(text)
        known = {f.name for f in fields(VehicleParams)}
        unknown = set(raw) - known
        if unknown:
            raise ValueError(f"unknown keys {sorted(unknown)}")
        for key in ("cog", "cob", "inertia", *_HYDRO_FIELDS):
            raw[key] = _vec(raw[key])
        for key in ("thruster_position", "thruster_axis"):
            raw[key] = tuple(_vec(v) for v in raw[key])
        if "motor_direction" in raw:
            raw["motor_direction"] = _vec(raw["motor_direction"])
        for key in ("mass", "buoyancy", "thrust_scale"):
            if key in raw:
                raw[key] = float(raw[key])
        params = VehicleParams(**raw)
    except (KeyError, TypeError, ValueError, tomllib.TOMLDecodeError) as exc:
        raise ValueError(f"bad vehicle parameter file {name_or_path}: {exc}") from exc
    for key in ("cog", "cob", "inertia", "thruster_position", "thruster_axis", *_HYDRO_FIELDS):
        value = getattr(params, key)
        want = 6 if key in _HYDRO_FIELDS else 3
        items = value if key.startswith("thruster") else (value,)
        if any(len(v) != want for v in items):
            raise ValueError(f"bad vehicle parameter file {name_or_path}: {key} needs {want} numbers each")
    return params
