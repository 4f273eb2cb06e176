"""What acts on the vehicle besides its thrusters' commands, in the numbers the plant and the sensors use:
the nominal vehicle is `Effects(thruster_gain=[1.0] * n)`; the simulator's faults (`aura.sim.faults`) set
the rest."""

from dataclasses import dataclass


@dataclass
class Tether:
    """A taut tether from an attachment point at the rear of the vehicle to an anchor: it pulls with
    `force` N plus `stiffness` N/m per metre the vehicle moves away from where it snagged."""

    direction: tuple[float, float, float]  # world (NED) unit vector toward the anchor, fixed at onset
    force: float
    stiffness: float
    origin: tuple[float, float, float] | None = None  # vehicle position at onset, set by the plant

    def world_force(self, pos: tuple[float, float, float]) -> tuple[float, float, float]:
        if self.origin is None:
            self.origin = pos
        dx, dy, dz = self.direction
        away = -((pos[0] - self.origin[0]) * dx + (pos[1] - self.origin[1]) * dy + (pos[2] - self.origin[2]) * dz)
        mag = max(0.0, self.force + self.stiffness * away)
        return (mag * dx, mag * dy, mag * dz)


@dataclass
class Effects:
    """What the active faults do (none, for the twin), in the numbers the plant and the sensors use."""

    thruster_gain: list[float]
    drag_factor: float = 1.0
    buoyancy_delta: float = 0.0  # N, added to buoyancy
    com_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)  # body FRD, m, where the weight now acts
    current: tuple[float, float, float] = (0.0, 0.0, 0.0)  # water velocity, NED m/s
    tether: Tether | None = None
    heading_bias: float = 0.0  # rad
    depth_drift_rate: float = 0.0  # m/s; positive reads shallower (ALT_HOLD then sinks the vehicle)
    depth_drift_since: float = 0.0
    active: tuple[str, ...] = ()
