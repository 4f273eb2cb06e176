"""A whole simulated vehicle: plant, sensors, controller, faults and pilot, stepped at a fixed period."""

from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from aura.common.vehicle.controller import NEUTRAL_RC, Controller
from aura.common.vehicle.model import Plant, TrueState
from aura.common.vehicle.params import VehicleParams, load_params
from aura.sim.faults import FaultSet, InjectedFault, parse_fault
from aura.sim.pilot import Pilot, profile
from aura.sim.sensors import Measurement, Noise, Sensors


@dataclass(frozen=True, slots=True)
class Sample:
    """One control period's outcome."""

    t: float
    mode: str
    armed: bool
    rc: tuple[float, ...]  # pilot's RC 1-6, µs
    servo: tuple[float, ...]  # SERVO_OUTPUT_RAW, µs, one per motor
    measured: Measurement
    true: TrueState
    voltage: float  # true battery voltage, V
    current: float  # true battery current of the thrusters, A (measured.current is what the vehicle reports)
    faults: tuple[str, ...]  # the active faults


@dataclass(frozen=True)
class Battery:
    """A 4S pack: open-circuit voltage falling slowly with time, sagging with current."""

    voltage: float = 15.8
    discharge_per_hour: float = 0.4
    resistance: float = 0.01  # ohm

    def at(self, t: float, current: float) -> float:
        return self.voltage - self.discharge_per_hour * t / 3600.0 - self.resistance * current


class Simulation:
    """`step()` advances one control period (physics_dt x substeps) and returns a Sample.

    The pilot is a scripted profile name, a function of time, or None to drive it with `command()`
    (as `aura sim` does from MANUAL_CONTROL). Faults are `NAME[:key=value,...]` strings or Faults.
    """

    def __init__(
        self,
        params: VehicleParams | str = "bluerov2",
        *,
        pilot: str | Pilot | None = "hover",
        faults: Sequence[str | InjectedFault] = (),
        fault_at: float = 0.0,
        seed: int | None = 0,
        noise: Noise | None = None,
        physics_dt: float = 0.004,
        substeps: int = 5,
        initial_depth: float = 5.0,
        initial_yaw: float = 0.0,
        battery: Battery | None = None,
        armed: bool = True,
    ) -> None:
        self.params = load_params(params) if isinstance(params, str) else params
        self.rng = np.random.default_rng(seed)
        self.plant = Plant(self.params, physics_dt, substeps)
        self.plant.set_state(depth=initial_depth, yaw=initial_yaw)
        self.sensors = Sensors(self.rng, noise or Noise())
        self.controller = Controller(self.params.frame, direction=self.params.directions)
        parsed = tuple(
            f if isinstance(f, InjectedFault) else parse_fault(f, fault_at, self.params.n_thrusters) for f in faults
        )
        self.faults = FaultSet(parsed, self.params)
        self.pilot = profile(pilot) if isinstance(pilot, str) else pilot
        self.battery = battery or Battery()
        self.dt = self.plant.control_dt
        self.t = 0.0
        self.armed = armed
        self.mode = "ALT_HOLD"
        self.rc: tuple[float, ...] = NEUTRAL_RC
        self.servo: tuple[float, ...] = (1500.0,) * self.params.n_thrusters

    def command(self, mode: str | None = None, rc: Sequence[float] | None = None, armed: bool | None = None) -> None:
        """Set the pilot's inputs when no scripted pilot flies (the values hold until changed)."""
        if mode is not None:
            self.mode = mode
        if rc is not None:
            self.rc = tuple(float(x) for x in rc[:6])
        if armed is not None:
            self.armed = armed

    def step(self) -> Sample:
        if self.pilot is not None:
            self.mode, self.rc = self.pilot(self.t)
        true = self.plant.state()
        effects = self.faults.effects(self.t, true.yaw)
        voltage = self.battery.at(self.t, self.plant.current_draw)
        measured = self.sensors.measure(true, self.t, voltage, effects, self.plant.current_draw)
        servo = self.controller.update(self.mode, self.armed, self.rc, measured, self.dt)
        self.servo = tuple(servo)
        sample = Sample(
            self.t, self.mode, self.armed, self.rc, self.servo, measured, true, voltage,
            self.plant.current_draw, effects.active,
        )  # fmt: skip
        self.plant.advance(servo, voltage, effects)
        self.t += self.dt
        return sample

    def run(self, duration: float, every: int = 1) -> Iterator[Sample]:
        """Step for `duration` seconds, yielding every `every`-th sample."""
        for i in range(round(duration / self.dt)):
            sample = self.step()
            if i % every == 0:
                yield sample
