"""The BlueROV2 vehicle model, shared by `aura sim`, the twin, calibration and the benchmarks.

Conventions: NED world, FRD body, SI units (rad, m, m/s, N), depth positive down, PWM in µs.

- `load_params(name_or_path) -> VehicleParams` — built-in sets `bluerov2` (frame `vectored`, 6
  thrusters, trimmed +0.05 kg buoyant), `heavy_vonbenzon2022`, `heavy_wu2018` (`vectored_6dof`, 8),
  or any TOML file (what `aura twin fit` writes: `VehicleParams.save(path)`). A file may give
  `motor_direction` (ArduSub's MOT_n_DIRECTION, +1/-1 per motor): outputs mirror, the motion stays.
  `params.randomised(rng)` is the sim-to-real gap (hydrodynamics between the two Heavy sets, mass
  ±3%, buoyancy ±0.5% of displacement, thrust ±10%).
- `Simulation(params, pilot="mission", faults=["thruster_failure:thruster=3"], fault_at=60, seed=1)`:
  `.step() -> Sample` advances one control period `.dt` (0.02 s: physics 250 Hz, controller and
  hydrodynamic wrench 50 Hz, damping exact at steady state); `.run(duration, every)` yields Samples.
  A Sample holds `t`, `mode`, `armed`, `rc` (RC 1-6), `servo` (SERVO_OUTPUT_RAW), `measured`
  (Measurement: roll, pitch, yaw, p, q, r, depth, climb, heading, pressure_depth, vn, ve, vd,
  voltage, current), `true` (TrueState), `voltage`, `current` (the thrusters' true draw), `faults`.
  With `pilot=None`, drive it with `.command(mode, rc, armed)`.
- `LinkModel(frame=..., rates=ARDUSUB_RATES, publish_hz=10)(sample) -> Telemetry | None`: what
  `aura telemetry` would publish for a Sample (each message at its own rate, values with their age),
  for feeding the twin and calibrating the detector without MAVLink; `sample_values(sample)`.
- Parts: `Plant` (MuJoCo physics; `advance(pwm, voltage, effects)`, `state()`, `set_state(...)`),
  `Controller(frame, direction=...).update(mode, armed, rc, measured, dt) -> pwm`, `Mixer(frame)`, `T200`,
  `Sensors`/`Noise`/`QUIET`, `parse_fault(spec, onset)`, `FaultSet`, `FAULT_PARAMETERS` (`OUTSIDE_TAXONOMY`),
  `profile(name)` and `PROFILES` (hover, descend, yaw, transit, mission), `MODE_NUMBERS`.
"""

from aura.common.thruster import T200
from aura.common.vehicle.controller import MODE_NUMBERS, MODES, NEUTRAL_RC, Controller, Gains, Measured
from aura.common.vehicle.faults import FAULT_PARAMETERS, OUTSIDE_TAXONOMY, Effects, Fault, FaultSet, parse_fault
from aura.common.vehicle.link import ARDUSUB_RATES, FAST_RATES, LinkModel, requested_rates, sample_values
from aura.common.vehicle.mixer import FRAMES, Mixer, output_to_pwm
from aura.common.vehicle.model import Plant, TrueState, build_mjcf
from aura.common.vehicle.params import BUILTIN_SETS, GRAVITY, VehicleParams, load_params
from aura.common.vehicle.pilot import PROFILES, Pilot, profile
from aura.common.vehicle.sensors import QUIET, Measurement, Noise, Sensors
from aura.common.vehicle.simulation import Battery, Sample, Simulation

__all__ = [
    "ARDUSUB_RATES",
    "BUILTIN_SETS",
    "FAST_RATES",
    "FAULT_PARAMETERS",
    "FRAMES",
    "GRAVITY",
    "MODES",
    "MODE_NUMBERS",
    "NEUTRAL_RC",
    "OUTSIDE_TAXONOMY",
    "PROFILES",
    "QUIET",
    "T200",
    "Battery",
    "Controller",
    "Effects",
    "Fault",
    "FaultSet",
    "Gains",
    "LinkModel",
    "Measured",
    "Measurement",
    "Mixer",
    "Noise",
    "Pilot",
    "Plant",
    "Sample",
    "Sensors",
    "Simulation",
    "TrueState",
    "VehicleParams",
    "build_mjcf",
    "load_params",
    "output_to_pwm",
    "parse_fault",
    "profile",
    "requested_rates",
    "sample_values",
]
