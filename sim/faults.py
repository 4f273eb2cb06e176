"""Faults from the taxonomy, parsed from `NAME[:key=value,...]` (the simulator's `--fault` syntax).

Each fault acts from its onset on the plant (thrusters, hydrostatics, drag, current, tether) or on the
sensors (heading, depth). `FaultSet` turns the active faults into the numbers the plant and the sensors
use, so the per-step code stays plain arithmetic.
"""

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

from aura.common.vehicle.effects import Effects, Tether
from aura.common.vehicle.params import GRAVITY, VehicleParams

# name → {parameter: default}; None marks a required parameter. Names match common/data/faults.toml, but for
# OUTSIDE_TAXONOMY's.
FAULT_PARAMETERS: dict[str, dict[str, float | str | None]] = {
    "thruster_failure": {"thruster": None},
    "thruster_degradation": {"thruster": None, "efficiency": 0.5},
    "tether_snag": {"force": 20.0, "azimuth": 180.0, "elevation": 0.0, "stiffness": 0.0, "reference": "body"},
    "payload_shift": {"roll": 0.0, "pitch": 0.0},
    "magnetic_interference": {"bias": 20.0},
    "buoyancy_loss": {"mass": 0.3},
    "depth_sensor_drift": {"rate": 0.05},
    "entanglement_drag": {"factor": 1.5},
    "water_current": {"speed": 0.2, "direction": 90.0},
    "ballast_lost": {"mass": 0.5},
    "thruster_reversed": {"thruster": None},
}
# Faults the simulator flies that the taxonomy does not describe, so that learning a cause the operator names
# can be tried on physics of its own: a trim weight come off the frame leaves the vehicle lighter than trimmed
# (the taxonomy knows only the heavier vehicle of a leak or lost foam); a thruster wired or propped the wrong way
# round pushes against its command (the taxonomy knows thrusters that push less, not backwards).
OUTSIDE_TAXONOMY: frozenset[str] = frozenset({"ballast_lost", "thruster_reversed"})
_STRING_CHOICES = {"reference": ("body", "world")}


def fault_spec(name: str, decimals: Mapping[str, int] | None = None, /, **values: float | str) -> str:
    """The `--fault` spec of ``name`` with these parameter values, written in FAULT_PARAMETERS' order: the one
    way every bench and calibration writes the faults it flies. A number is written with ``decimals[key]``
    decimals where given, else as `:g`; an unknown fault or parameter, or a required one missing, is refused."""
    known = FAULT_PARAMETERS.get(name)
    if known is None:
        raise ValueError(f"unknown fault {name!r}; known: {', '.join(FAULT_PARAMETERS)}")
    unknown = sorted(set(values) - set(known))
    if unknown:
        raise ValueError(f"fault {name}: unknown parameter {', '.join(unknown)}; it takes {', '.join(known)}")
    missing = [k for k, default in known.items() if default is None and k not in values]
    if missing:
        raise ValueError(f"fault {name}: {', '.join(missing)} is required")
    places = decimals or {}

    def text(key: str, value: float | str) -> str:
        if isinstance(value, str):
            return value
        return f"{value:.{places[key]}f}" if key in places else f"{value:g}"

    given = [f"{k}={text(k, values[k])}" for k in known if k in values]
    return f"{name}:{','.join(given)}" if given else name


@dataclass(frozen=True)
class InjectedFault:
    """One injected fault: its taxonomy name, its parameters and its onset (vehicle time, s)."""

    name: str
    params: Mapping[str, float | str]
    onset: float = 0.0

    def num(self, key: str) -> float:
        value = self.params[key]
        assert isinstance(value, float)
        return value

    def __str__(self) -> str:
        args = ",".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in self.params.items())
        return f"{self.name}:{args}@{self.onset:g}s"


def parse_fault(spec: str, onset: float = 0.0, n_thrusters: int = 8) -> InjectedFault:
    """`thruster_failure:thruster=3` → InjectedFault. `at=SECONDS` inside the spec overrides `onset`."""
    name, _, rest = spec.strip().partition(":")
    if name not in FAULT_PARAMETERS:
        raise ValueError(f"unknown fault {name!r}; valid: {', '.join(FAULT_PARAMETERS)}")
    allowed = FAULT_PARAMETERS[name]
    given: dict[str, str] = {}
    for item in filter(None, (s.strip() for s in rest.split(","))):
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or (key not in allowed and key != "at"):
            raise ValueError(
                f"fault {name}: bad parameter {item!r}; valid: {', '.join([*allowed, 'at'])} as key=value"
            )
        given[key] = value.strip()
    if "at" in given:
        onset = _number(name, "at", given.pop("at"))
    params: dict[str, float | str] = {}
    for key, default in allowed.items():
        if key in given:
            choices = _STRING_CHOICES.get(key)
            if choices is not None:
                if given[key] not in choices:
                    raise ValueError(f"fault {name}: {key} must be one of {', '.join(choices)}")
                params[key] = given[key]
            else:
                params[key] = _number(name, key, given[key])
        elif default is None:
            raise ValueError(f"fault {name} needs {key}=...")
        else:
            params[key] = default
    fault = InjectedFault(name, params, float(onset))
    _validate(fault, n_thrusters)
    return fault


def _number(name: str, key: str, text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"fault {name}: {key}={text!r} is not a number") from None
    if not math.isfinite(value):
        raise ValueError(f"fault {name}: {key} must be finite")
    return value


def _validate(f: InjectedFault, n_thrusters: int) -> None:
    if "thruster" in f.params:
        n = f.num("thruster")
        if n != int(n) or not 1 <= n <= n_thrusters:
            raise ValueError(f"fault {f.name}: thruster must be 1..{n_thrusters}, got {n:g}")
    if f.name == "thruster_degradation" and not 0.0 <= f.num("efficiency") <= 1.0:
        raise ValueError("fault thruster_degradation: efficiency must be within 0..1")
    if f.name == "payload_shift" and not all(abs(f.num(k)) < 60.0 for k in ("roll", "pitch")):
        raise ValueError("fault payload_shift: roll and pitch must be within ±60 degrees")
    if f.name == "tether_snag" and (f.num("force") < 0 or f.num("stiffness") < 0):
        raise ValueError("fault tether_snag: force and stiffness must be non-negative")
    if f.name == "entanglement_drag" and f.num("factor") < 0:
        raise ValueError("fault entanglement_drag: factor must be non-negative")
    magnitude = {"water_current": "speed", "buoyancy_loss": "mass", "ballast_lost": "mass"}.get(f.name)
    if magnitude is not None and f.num(magnitude) < 0:
        raise ValueError(f"fault {f.name}: {magnitude} must be non-negative")


@dataclass
class FaultSet:
    """The faults of one run; `effects(t, yaw)` changes only when a fault's onset passes."""

    faults: tuple[InjectedFault, ...]
    params: VehicleParams
    _active: frozenset[int] = field(default=frozenset(), init=False)
    _effects: Effects | None = field(default=None, init=False)

    @classmethod
    def parse(
        cls, specs: Iterable[str], params: VehicleParams, onset: float = 0.0
    ) -> "FaultSet":
        return cls(tuple(parse_fault(s, onset, params.n_thrusters) for s in specs), params)

    def next_onset(self, t: float) -> float:
        return min((f.onset for f in self.faults if f.onset > t), default=math.inf)

    def effects(self, t: float, yaw: float) -> Effects:
        """The current effects; `yaw` is the true heading, used by body-relative directions at onset."""
        active = frozenset(i for i, f in enumerate(self.faults) if f.onset <= t)
        if self._effects is None or active != self._active:
            previous = self._effects
            self._active = active
            self._effects = self._build(active, yaw, previous)
        return self._effects

    def _build(self, active: frozenset[int], yaw: float, previous: Effects | None) -> Effects:
        p = self.params
        e = Effects(thruster_gain=[1.0] * p.n_thrusters)
        h = p.cob[2] - p.cog[2]  # CoB above CoG is negative in FRD
        for i in sorted(active):
            f = self.faults[i]
            e.active = (*e.active, str(f))
            if f.name == "thruster_failure":
                e.thruster_gain[int(f.num("thruster")) - 1] = 0.0
            elif f.name == "thruster_degradation":
                e.thruster_gain[int(f.num("thruster")) - 1] *= f.num("efficiency")
            elif f.name == "thruster_reversed":
                e.thruster_gain[int(f.num("thruster")) - 1] *= -1.0
            elif f.name == "entanglement_drag":
                e.drag_factor *= f.num("factor")
            elif f.name == "buoyancy_loss":
                e.buoyancy_delta -= f.num("mass") * GRAVITY
            elif f.name == "ballast_lost":
                e.buoyancy_delta += f.num("mass") * GRAVITY
            elif f.name == "payload_shift":
                # Weight W at CoG + d balances buoyancy B acting |h| above: W d = B |h| tan(angle).
                arm = p.buoyancy * abs(h) / (p.mass * GRAVITY)
                dx, dy, dz = e.com_offset
                e.com_offset = (
                    dx - arm * math.tan(math.radians(f.num("pitch"))),
                    dy + arm * math.tan(math.radians(f.num("roll"))),
                    dz,
                )
            elif f.name == "magnetic_interference":
                e.heading_bias += math.radians(f.num("bias"))
            elif f.name == "depth_sensor_drift":
                e.depth_drift_rate += f.num("rate")
                e.depth_drift_since = f.onset
            elif f.name == "water_current":
                d = math.radians(f.num("direction"))
                s = f.num("speed")
                cn, ce, cd = e.current
                e.current = (cn + s * math.cos(d), ce + s * math.sin(d), cd)
            elif f.name == "tether_snag":
                if previous is not None and previous.tether is not None:
                    e.tether = previous.tether  # keep the anchor fixed at the first onset
                    continue
                az = math.radians(f.num("azimuth")) + (yaw if f.params["reference"] == "body" else 0.0)
                el = math.radians(f.num("elevation"))  # positive: the anchor is above
                e.tether = Tether(
                    (math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), -math.sin(el)),
                    f.num("force"),
                    f.num("stiffness"),
                )
        return e
