"""The plant: a MuJoCo free body with hydrostatics, hydrodynamics and T200 thrusters.

MuJoCo's world is NED (gravity along +z) and the body frame FRD, so no axis conversions are needed.
The body origin is the centre of gravity. Added mass: rotational in the free joint's body-frame
armature (exact); translational in its world-frame armature (horizontal: mean of Xu', Yv'; vertical:
Zw'), exact for a level vehicle, which the controller keeps, and implicit in MuJoCo's mass matrix, so a
heave added mass above the vehicle's own mass stays stable. Buoyancy acts at the centre of buoyancy.

The hydrodynamic wrench is computed with plain floats once per control period (50 Hz by default)
and held for the physics substeps (250 Hz). The held damping is the full -(D_lin + D_quad |nu|) nu, so
terminal speeds are exact; it is capped at the force that would stop the motion within one period, so
a stiff damping (D h > M) cannot overshoot.
"""

import math
from dataclasses import dataclass

import mujoco

from aura.common.thruster import T200, voltage_scale
from aura.common.vehicle.effects import Effects
from aura.common.vehicle.params import GRAVITY, VehicleParams

HULL_HEIGHT = 0.25  # m, for how much buoyancy is left when the vehicle breaches the surface


@dataclass(frozen=True, slots=True)
class TrueState:
    """The plant's state: NED position, ZYX Euler angles, body rates, NED and body velocities."""

    north: float
    east: float
    depth: float
    roll: float
    pitch: float
    yaw: float
    p: float
    q: float
    r: float
    vn: float
    ve: float
    vd: float
    u: float
    v: float
    w: float


def build_mjcf(params: VehicleParams, timestep: float = 0.004) -> str:
    """The MJCF of the vehicle (added mass is set on the compiled model's dof_armature)."""
    ix, iy, iz = params.inertia
    cx, cy, cz = params.cog
    sites = "\n".join(
        f'      <site name="thruster{i + 1}" pos="{px - cx:g} {py - cy:g} {pz - cz:g}" '
        f'zaxis="{ax:g} {ay:g} {az:g}" size="0.02"/>'
        for i, ((px, py, pz), (ax, ay, az)) in enumerate(
            zip(params.thruster_position, params.thruster_axis, strict=True)
        )
    )
    bx, by, bz = (b - c for b, c in zip(params.cob, params.cog, strict=True))
    return f"""<mujoco model="{params.name}">
  <option timestep="{timestep:g}" gravity="0 0 {GRAVITY:g}" integrator="implicitfast"
          density="0" viscosity="0"/>
  <worldbody>
    <body name="vehicle" pos="0 0 0">
      <freejoint name="root"/>
      <inertial pos="0 0 0" mass="{params.mass:g}" diaginertia="{ix:g} {iy:g} {iz:g}"/>
      <geom name="hull" type="box" size="0.23 0.17 0.13" contype="0" conaffinity="0" mass="0"/>
      <site name="cob" pos="{bx:g} {by:g} {bz:g}" size="0.01"/>
{sites}
    </body>
  </worldbody>
</mujoco>
"""


class Plant:
    """The vehicle's physics. `advance(pwm, voltage, effects)` runs one control period."""

    def __init__(self, params: VehicleParams, physics_dt: float = 0.004, substeps: int = 5) -> None:
        self.params = params
        self.physics_dt = physics_dt
        self.substeps = substeps
        self.control_dt = physics_dt * substeps
        self.model = mujoco.MjModel.from_xml_string(build_mjcf(params, physics_dt))
        xm, ym, zm, km, mm, nm = params.added_mass
        self.model.dof_armature[:] = [(xm + ym) / 2.0, (xm + ym) / 2.0, zm, km, mm, nm]
        self.data = mujoco.MjData(self.model)
        self.t200 = T200()
        m = params.mass
        self._eff_mass = (m + xm, m + ym, m + zm, params.inertia[0] + km, params.inertia[1] + mm,
                          params.inertia[2] + nm)
        self._cob = tuple(b - c for b, c in zip(params.cob, params.cog, strict=True))
        # Each thruster's unit wrench in the body frame: axis and position x axis.
        self._thruster_wrench: list[tuple[float, float, float, float, float, float]] = []
        for (tx, ty, tz), axis, d in zip(params.thruster_position, params.thruster_axis, params.directions,
                                         strict=True):
            # A reversed motor (MOT_n_DIRECTION -1) gets mirrored PWMs and pushes along -axis for PWM > 1500.
            ax, ay, az = (d * a for a in axis)
            px, py, pz = tx - params.cog[0], ty - params.cog[1], tz - params.cog[2]
            self._thruster_wrench.append((ax, ay, az, py * az - pz * ay, pz * ax - px * az, px * ay - py * ax))
        self.thrust = [0.0] * params.n_thrusters
        self.current_draw = 0.0
        self.set_state(depth=0.0)

    def set_state(
        self,
        *,
        north: float = 0.0,
        east: float = 0.0,
        depth: float = 0.0,
        roll: float = 0.0,
        pitch: float = 0.0,
        yaw: float = 0.0,
        rates: tuple[float, float, float] = (0.0, 0.0, 0.0),
        velocity_ned: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> None:
        d = self.data
        d.qpos[:] = [north, east, depth, *_quat_from_euler(roll, pitch, yaw)]
        d.qvel[:] = [*velocity_ned, *rates]
        mujoco.mj_forward(self.model, d)

    @property
    def time(self) -> float:
        return float(self.data.time)

    def advance(self, pwm: list[float], voltage: float, effects: Effects) -> None:
        """Hold the thrusters at `pwm` and the hydrodynamic wrench for one control period."""
        p = self.params
        qpos = self.data.qpos.tolist()
        qvel = self.data.qvel.tolist()
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = _rot(qpos[3], qpos[4], qpos[5], qpos[6])
        # Relative velocity through the water, in the body frame.
        cn, ce, cd = effects.current
        wn, we, wd = qvel[0] - cn, qvel[1] - ce, qvel[2] - cd
        nu = (
            r00 * wn + r10 * we + r20 * wd,
            r01 * wn + r11 * we + r21 * wd,
            r02 * wn + r12 * we + r22 * wd,
            qvel[3],
            qvel[4],
            qvel[5],
        )
        # Damping -(D_lin + D_quad |nu|) nu, held over the period. Exact at steady state (thrust balances
        # damping, so terminal speeds are the analytic ones); capped at the force that would stop the
        # motion within one period, so that a stiff damping (c h > M) cannot overshoot and oscillate.
        h = self.control_dt
        k = effects.drag_factor
        fb = [0.0] * 6
        for i in range(6):
            c = k * (p.linear_damping[i] + p.quadratic_damping[i] * abs(nu[i]))
            cap = self._eff_mass[i] / h
            fb[i] = -nu[i] * (c if c < cap else cap)
        # Thrusters.
        gains = effects.thruster_gain
        scale = p.thrust_scale
        at = self.t200.at
        vs = voltage_scale(voltage)
        amps = 0.0
        for i, wrench in enumerate(self._thruster_wrench):
            table_thrust, table_amps = at(pwm[i])
            thrust = table_thrust * vs * scale * gains[i]
            self.thrust[i] = thrust
            amps += table_amps * abs(gains[i])  # a reversed thruster draws what a forward one does
            if thrust:
                for j in range(6):
                    fb[j] += thrust * wrench[j]
        self.current_draw = amps * vs
        # Body wrench to world; then buoyancy at the CoB, the weight's moment if the CoM moved, tether.
        fx = r00 * fb[0] + r01 * fb[1] + r02 * fb[2]
        fy = r10 * fb[0] + r11 * fb[1] + r12 * fb[2]
        fz = r20 * fb[0] + r21 * fb[1] + r22 * fb[2]
        tx = r00 * fb[3] + r01 * fb[4] + r02 * fb[5]
        ty = r10 * fb[3] + r11 * fb[4] + r12 * fb[5]
        tz = r20 * fb[3] + r21 * fb[4] + r22 * fb[5]
        submerged = min(1.0, max(0.0, 0.5 + qpos[2] / HULL_HEIGHT))
        buoy = (p.buoyancy + effects.buoyancy_delta) * submerged
        bx, by, bz = self._cob
        # r x (0, 0, -B) with r = R cob
        rx, ry = r00 * bx + r01 * by + r02 * bz, r10 * bx + r11 * by + r12 * bz
        fz -= buoy
        tx -= ry * buoy
        ty += rx * buoy
        ox, oy, oz = effects.com_offset
        if ox or oy or oz:
            weight = p.mass * GRAVITY
            rx, ry = r00 * ox + r01 * oy + r02 * oz, r10 * ox + r11 * oy + r12 * oz
            tx += ry * weight
            ty -= rx * weight
        if effects.tether is not None:
            gx, gy, gz = effects.tether.world_force((qpos[0], qpos[1], qpos[2]))
            # Attached at the tether penetrator, at the rear of the hull.
            ax, ay, az = -0.2 * r00, -0.2 * r10, -0.2 * r20
            fx, fy, fz = fx + gx, fy + gy, fz + gz
            tx += ay * gz - az * gy
            ty += az * gx - ax * gz
            tz += ax * gy - ay * gx
        self.data.xfrc_applied[1] = (fx, fy, fz, tx, ty, tz)
        mujoco.mj_step(self.model, self.data, nstep=self.substeps)

    def state(self) -> TrueState:
        qpos = self.data.qpos.tolist()
        qvel = self.data.qvel.tolist()
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = _rot(qpos[3], qpos[4], qpos[5], qpos[6])
        vn, ve, vd = qvel[0], qvel[1], qvel[2]
        return TrueState(
            north=qpos[0],
            east=qpos[1],
            depth=qpos[2],
            roll=math.atan2(r21, r22),
            pitch=math.asin(max(-1.0, min(1.0, -r20))),
            yaw=math.atan2(r10, r00),
            p=qvel[3],
            q=qvel[4],
            r=qvel[5],
            vn=vn,
            ve=ve,
            vd=vd,
            u=r00 * vn + r10 * ve + r20 * vd,
            v=r01 * vn + r11 * ve + r21 * vd,
            w=r02 * vn + r12 * ve + r22 * vd,
        )


Mat3 = tuple[float, float, float, float, float, float, float, float, float]


def _rot(w: float, x: float, y: float, z: float) -> Mat3:
    """Rotation matrix (body → world), row-major, of a unit quaternion."""
    return (
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    )  # fmt: skip


def _quat_from_euler(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )
