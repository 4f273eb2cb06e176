"""The BlueROV2 vehicle model the simulator and the twin share: plant, controller, mixer, parameters, effects.

Conventions: NED world, FRD body, SI units (rad, m, m/s, N), depth positive down, PWM in µs.

- `load_params(name_or_path) -> VehicleParams` — built-in sets `bluerov2` (frame `vectored`, 6
  thrusters, trimmed +0.05 kg buoyant), `heavy_vonbenzon2022`, `heavy_wu2018` (`vectored_6dof`, 8),
  or any TOML file (what `aura twin fit` writes: `VehicleParams.save(path)`). A file may give
  `motor_direction` (ArduSub's MOT_n_DIRECTION, +1/-1 per motor): outputs mirror, the motion stays.
  `params.randomised(rng)` is the sim-to-real gap (hydrodynamics between the two Heavy sets, mass
  ±3%, buoyancy ±0.5% of displacement, thrust ±10%).
- Parts: `Plant` (MuJoCo physics; `advance(pwm, voltage, effects)`, `state()`, `set_state(...)`),
  `Controller(frame, direction=...).update(mode, armed, rc, measured, dt) -> pwm`, `Mixer(frame)`, `T200`,
  `Effects` (what acts on the plant besides the commands: nominal for the twin, the faults' in the
  simulator), `MODE_NUMBERS`.

The simulator (faults, pilot, sensors, the simulation loop, the link model) is `aura.sim`'s; nothing here
imports it.
"""

from typing import TYPE_CHECKING, Any

from aura.common.thruster import T200
from aura.common.vehicle.controller import MODE_NUMBERS, MODES, NEUTRAL_RC, Controller, Gains, Measured
from aura.common.vehicle.effects import Effects, Tether
from aura.common.vehicle.mixer import FRAMES, Mixer, output_to_pwm
from aura.common.vehicle.params import BUILTIN_SETS, GRAVITY, VehicleParams, load_params

if TYPE_CHECKING:
    from aura.common.vehicle.model import Plant, TrueState, build_mjcf

# The MuJoCo plant, imported when first asked for: the telemetry service needs only MODE_NUMBERS of this package,
# and importing mujoco would add about a second to its start (and so to its recovery after a crash).
_LAZY = {"Plant", "TrueState", "build_mjcf"}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        from aura.common.vehicle import model

        return getattr(model, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

__all__ = [
    "BUILTIN_SETS",
    "FRAMES",
    "GRAVITY",
    "MODES",
    "MODE_NUMBERS",
    "NEUTRAL_RC",
    "T200",
    "Controller",
    "Effects",
    "Gains",
    "Measured",
    "Mixer",
    "Plant",
    "Tether",
    "TrueState",
    "VehicleParams",
    "build_mjcf",
    "load_params",
    "output_to_pwm",
]
