"""Fidelity of the vehicle model the twin flies, against values worked out from the parameters alone."""

import dataclasses
import math
import statistics

import pytest

from aura.common.vehicle import BUILTIN_SETS, T200, VehicleParams, load_params
from aura.sim.sensors import QUIET
from aura.sim.simulation import Simulation

FULL_FORWARD = (1500, 1500, 1500, 1500, 1900, 1500)
FULL_YAW = (1500, 1500, 1500, 1900, 1500, 1500)


def terminal_speed(linear: float, quadratic: float, force: float) -> float:
    """The speed where linear + quadratic damping balance `force`."""
    if quadratic == 0.0:
        return force / linear
    return (-linear + math.sqrt(linear * linear + 4.0 * quadratic * force)) / (2.0 * quadratic)


def thruster_wrench(params: VehicleParams, servo: tuple[float, ...], voltage: float) -> list[float]:
    """Body force and moment about the CoG of the thrusters at these PWMs: T200 table x the frame's geometry."""
    t200 = T200()
    wrench = [0.0] * 6
    for pwm, pos, ax in zip(servo, params.thruster_position, params.thruster_axis, strict=True):
        f = t200.thrust(pwm, voltage) * params.thrust_scale
        r = [p - c for p, c in zip(pos, params.cog, strict=True)]
        moment = (r[1] * ax[2] - r[2] * ax[1], r[2] * ax[0] - r[0] * ax[2], r[0] * ax[1] - r[1] * ax[0])
        for j, v in enumerate((*ax, *moment)):
            wrench[j] += f * v
    return wrench


@pytest.mark.parametrize("name", BUILTIN_SETS)
def test_terminal_forward_speed_matches_the_damping(name: str) -> None:
    params = load_params(name)
    sim = Simulation(params, pilot=None, noise=QUIET)
    sim.command("STABILIZE", FULL_FORWARD, armed=True)
    end = list(sim.run(40.0))[-1]
    assert end.servo[:4] == (1100.0, 1100.0, 1900.0, 1900.0)  # the mixed PWMs of full forward
    force = thruster_wrench(params, end.servo, end.voltage)[0]
    expected = terminal_speed(params.linear_damping[0], params.quadratic_damping[0], force)
    assert end.true.u == pytest.approx(expected, rel=0.05)


@pytest.mark.parametrize("name", BUILTIN_SETS)
def test_full_yaw_reaches_the_rate_the_damping_predicts(name: str) -> None:
    params = load_params(name)
    sim = Simulation(params, pilot=None, noise=QUIET)
    sim.command("MANUAL", FULL_YAW, armed=True)
    end = list(sim.run(20.0))[-1]
    assert end.servo[:4] == (1900.0, 1100.0, 1100.0, 1900.0)
    moment = thruster_wrench(params, end.servo, end.voltage)[5]
    expected = terminal_speed(params.linear_damping[5], params.quadratic_damping[5], moment)
    assert end.true.r == pytest.approx(expected, rel=0.05)


@pytest.mark.parametrize("degrees", [10.0, -6.0])
def test_a_payload_shift_settles_at_the_list_the_statics_predict(degrees: float) -> None:
    sim = Simulation("bluerov2", pilot=None, noise=QUIET, faults=[f"payload_shift:roll={degrees}"])
    sim.command("MANUAL", (1500.0,) * 6, armed=True)
    rolls = [s.true.roll for s in sim.run(90.0)][-1500:]  # the last 30 s: the mean of a decaying sway
    assert math.degrees(statistics.fmean(rolls)) == pytest.approx(degrees, rel=0.05)


def test_a_centre_of_mass_offset_in_the_parameters_settles_under_the_centre_of_buoyancy() -> None:
    base = load_params("heavy_vonbenzon2022")
    # CoG 5 mm to starboard and 4 mm forward of the CoB's vertical, CoB 10 mm above: the vehicle
    # rolls and pitches until the CoB is right above the CoG.
    params = dataclasses.replace(base, buoyancy=base.mass * 9.80665, cog=(0.004, 0.005, 0.0))
    sim = Simulation(params, pilot=None, noise=QUIET)
    sim.command("MANUAL", (1500.0,) * 8, armed=True)
    tail = list(sim.run(120.0))[-1500:]
    roll = statistics.fmean(s.true.roll for s in tail)
    pitch = statistics.fmean(s.true.pitch for s in tail)
    # Rotating the CoB offset (-0.004, -0.005, -0.01) by roll then pitch must bring it straight up.
    assert math.degrees(roll) == pytest.approx(math.degrees(math.atan2(0.005, 0.01)), rel=0.05)
    assert math.degrees(pitch) == pytest.approx(-math.degrees(math.atan2(0.004, math.hypot(0.005, 0.01))), rel=0.05)
