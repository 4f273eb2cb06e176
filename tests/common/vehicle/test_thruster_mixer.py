"""The T200 table and the AP_Motors6DOF mixer against the published figures (anchors: bluerov2.md)."""

import csv
import math
from importlib.resources import files

import pytest

from aura.common.thruster import KGF
from aura.common.vehicle import FRAMES, T200, Mixer, load_params, output_to_pwm

# ArduSub's factors (roll, pitch, yaw, throttle, forward, lateral), from AP_Motors6DOF::setup_motors.
ARDUSUB_FACTORS = {
    "vectored": [
        (0, 0, 1, 0, -1, 1),
        (0, 0, -1, 0, -1, -1),
        (0, 0, -1, 0, 1, 1),
        (0, 0, 1, 0, 1, -1),
        (1, 0, 0, -1, 0, 0),
        (-1, 0, 0, -1, 0, 0),
    ],
    "vectored_6dof": [
        (0, 0, 1, 0, -1, 1),
        (0, 0, -1, 0, -1, -1),
        (0, 0, -1, 0, 1, 1),
        (0, 0, 1, 0, 1, -1),
        (1, -1, 0, -1, 0, 0),
        (-1, -1, 0, -1, 0, 0),
        (1, 1, 0, -1, 0, 0),
        (-1, 1, 0, -1, 0, 0),
    ],
}
AXES = ("roll", "pitch", "yaw", "throttle", "forward", "lateral")


def table_rows() -> list[dict[str, str]]:
    text = (files("aura.common") / "data" / "t200_16v.csv").read_text("utf-8")
    return list(csv.DictReader(text.splitlines()))


def test_thrust_reproduces_every_row_of_the_table() -> None:
    t200 = T200()
    rows = table_rows()
    assert len(rows) == 201
    for row in rows:
        expected = float(row["thrust_kgf"]) * KGF
        assert t200.thrust(float(row["pwm_us"]), 16.0) == pytest.approx(expected, abs=1e-9)
        assert t200.current(float(row["pwm_us"]), 16.0) == pytest.approx(float(row["current_a"]), abs=1e-9)


def test_published_key_figures_and_deadband() -> None:
    t200 = T200()
    assert t200.thrust(1900) == pytest.approx(51.5, abs=0.1)
    assert t200.thrust(1100) == pytest.approx(-39.9, abs=0.1)
    for pwm in range(1472, 1529, 2):
        assert t200.thrust(pwm) == 0.0
    assert t200.thrust(1540) > 0.0 > t200.thrust(1460)
    # Beyond the table the thrust saturates.
    assert t200.thrust(2100) == t200.thrust(1900)
    assert t200.thrust(900) == t200.thrust(1100)


def test_interpolation_is_between_neighbours_and_monotonic() -> None:
    t200 = T200()
    previous = -math.inf
    for tenth in range(11000, 19001, 7):
        pwm = tenth / 10
        thrust = t200.thrust(pwm)
        assert thrust >= previous - 1e-9
        previous = thrust
    lo, hi = t200.thrust(1700), t200.thrust(1704)
    assert min(lo, hi) <= t200.thrust(1702) <= max(lo, hi)


def test_thrust_scales_with_battery_voltage_to_the_12v_sheet() -> None:
    t200 = T200()
    # Blue Robotics' 12 V sheet: +36.4 N / -28.4 N at full command.
    assert t200.thrust(1900, 12.0) == pytest.approx(36.4, rel=0.02)
    assert t200.thrust(1100, 12.0) == pytest.approx(-28.4, rel=0.02)
    assert t200.thrust(1900, 14.8) < t200.thrust(1900, 16.0)


@pytest.mark.parametrize("frame", sorted(FRAMES))
def test_mixer_has_ardusubs_factors(frame: str) -> None:
    mixer = Mixer(frame)
    assert [tuple(int(x) for x in f) for f in mixer.factors] == ARDUSUB_FACTORS[frame]


@pytest.mark.parametrize("frame", sorted(FRAMES))
@pytest.mark.parametrize("axis", range(6))
def test_each_axis_demand_gives_the_factor_column(frame: str, axis: int) -> None:
    mixer = Mixer(frame)
    demand = [0.0] * 6
    demand[axis] = 0.5
    expected = [1500 + 400 * 0.5 * f[axis] for f in ARDUSUB_FACTORS[frame]]
    assert mixer.pwm(tuple(demand)) == pytest.approx(expected)  # type: ignore[arg-type]


def test_mixer_clips_and_pwm_stays_within_limits() -> None:
    mixer = Mixer("vectored")
    out = mixer.outputs((0.0, 0.0, 1.0, 0.0, 1.0, 0.0))  # full yaw and full forward together
    assert max(out) == 1.0 and min(out) == -1.0
    assert output_to_pwm(2.0) == 1900.0 and output_to_pwm(-2.0) == 1100.0
    assert Mixer("vectored", direction=(-1.0, 1, 1, 1, 1, 1)).pwm((0, 0, 0, 0, 0.5, 0))[0] == 1700.0
    with pytest.raises(ValueError, match="unknown"):
        Mixer("hexa")


@pytest.mark.parametrize("name", ["bluerov2", "heavy_vonbenzon2022"])
def test_mixed_demands_push_the_vehicle_along_their_axis(name: str) -> None:
    """The mixer and the frame's geometry agree: each demand's thrust wrench points along its own axis."""
    params = load_params(name)
    mixer = Mixer(params.frame)
    t200 = T200()
    # Body wrench index for each demand: roll→K(3), pitch→M(4), yaw→N(5), throttle→-Z(2), forward→X(0), lat→Y(1)
    index = {"roll": 3, "pitch": 4, "yaw": 5, "throttle": 2, "forward": 0, "lateral": 1}
    sign = {"throttle": -1.0}
    for axis, k in index.items():
        if params.frame == "vectored" and axis == "pitch":
            continue  # the 6-thruster frame has no pitch control
        demand = [0.0] * 6
        demand[AXES.index(axis)] = 0.5
        wrench = [0.0] * 6
        for pwm, pos, ax in zip(mixer.pwm(tuple(demand)), params.thruster_position,  # type: ignore[arg-type]
                                params.thruster_axis, strict=True):
            f = t200.thrust(pwm)
            moment = (pos[1] * ax[2] - pos[2] * ax[1], pos[2] * ax[0] - pos[0] * ax[2], pos[0] * ax[1] - pos[1] * ax[0])
            for j, v in enumerate((*ax, *moment)):
                wrench[j] += f * v
        main = sign.get(axis, 1.0) * wrench[k]
        assert main > 0.5, f"{axis}: {wrench}"
        # Forces and moments compare in their own units: the other components of the same kind stay small.
        same_kind = range(3) if k < 3 else range(3, 6)
        for j in same_kind:
            if j != k:
                assert abs(wrench[j]) < 0.35 * main, f"{axis} leaks into {j}: {wrench}"
