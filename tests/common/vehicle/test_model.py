"""The plant, the parameter sets and the simulation loop."""

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from aura.common.vehicle import BUILTIN_SETS, GRAVITY, MODE_NUMBERS, Effects, Plant, build_mjcf, load_params
from aura.sim.pilot import PROFILES, profile
from aura.sim.sensors import QUIET
from aura.sim.simulation import Simulation

NEUTRAL = (1500.0,) * 6


def neutral(name: str = "bluerov2") -> object:
    p = load_params(name)
    return dataclasses.replace(p, buoyancy=p.mass * GRAVITY)


@pytest.mark.parametrize("name", BUILTIN_SETS)
def test_zero_thrust_holds_a_neutrally_buoyant_vehicles_depth(name: str) -> None:
    sim = Simulation(neutral(name), pilot=None, noise=QUIET, initial_depth=5.0)  # type: ignore[arg-type]
    sim.command("MANUAL", NEUTRAL, armed=True)
    samples = list(sim.run(30.0))
    assert all(s.servo == (1500.0,) * sim.params.n_thrusters for s in samples)
    assert max(abs(s.true.depth - 5.0) for s in samples) < 1e-3
    assert max(abs(s.true.roll) + abs(s.true.pitch) for s in samples) < 1e-6


def test_net_buoyancy_moves_the_vehicle_the_right_way() -> None:
    light = load_params("bluerov2")  # +0.49 N net buoyant
    sim = Simulation(light, pilot=None, noise=QUIET)
    sim.command("MANUAL", NEUTRAL, armed=True)
    end = list(sim.run(20.0))[-1]
    assert end.true.depth < 4.8  # rises (depth positive down)
    # Terminal heave speed where buoyancy meets damping: Zw w + Zww w^2 = net buoyancy.
    zl, zq = light.linear_damping[2], light.quadratic_damping[2]
    w = (-zl + math.sqrt(zl * zl + 4 * zq * light.net_buoyancy)) / (2 * zq)
    assert -end.true.vd == pytest.approx(w, rel=0.05)
    heavy = dataclasses.replace(light, buoyancy=light.mass * GRAVITY - 3.0)
    sim = Simulation(heavy, pilot=None, noise=QUIET)
    sim.command("MANUAL", NEUTRAL, armed=True)
    assert list(sim.run(10.0))[-1].true.depth > 5.2


def test_buoyancy_above_gravity_rights_a_list() -> None:
    plant = Plant(neutral())  # type: ignore[arg-type]
    plant.set_state(depth=5.0, roll=math.radians(20.0))
    effects = Effects(thruster_gain=[1.0] * 6)
    peak_after = 0.0
    for i in range(3000):  # 60 s
        plant.advance([1500.0] * 6, 15.8, effects)
        if i > 2500:
            peak_after = max(peak_after, abs(plant.state().roll))
    assert peak_after < math.radians(5.0)


def test_state_round_trip_through_set_state() -> None:
    plant = Plant(load_params("heavy_wu2018"))
    plant.set_state(north=1.0, east=-2.0, depth=3.0, roll=0.1, pitch=-0.2, yaw=2.5, rates=(0.01, 0.02, 0.03),
                    velocity_ned=(0.3, -0.1, 0.05))
    s = plant.state()
    got = (s.north, s.east, s.depth, s.roll, s.pitch, s.yaw, s.p, s.q, s.r, s.vn, s.ve, s.vd)
    assert got == pytest.approx((1.0, -2.0, 3.0, 0.1, -0.2, 2.5, 0.01, 0.02, 0.03, 0.3, -0.1, 0.05))


def test_mjcf_places_thrusters_relative_to_the_centre_of_gravity() -> None:
    xml = build_mjcf(load_params("heavy_wu2018"))  # CoG at z = 0.02
    assert 'name="thruster5" pos="0.12 0.218 -0.02"' in xml
    assert 'name="cob" pos="0 0 -0.02"' in xml


@pytest.mark.parametrize("name", BUILTIN_SETS)
def test_parameter_files_round_trip(name: str, tmp_path: Path) -> None:
    params = load_params(name)
    path = tmp_path / "fitted.toml"
    params.save(path)
    assert load_params(path) == params


def test_bad_parameter_files_are_refused_clearly(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="neither a built-in set"):
        load_params("no_such_vehicle")
    bad = tmp_path / "bad.toml"
    bad.write_text(load_params("bluerov2").to_toml() + "colour = 'yellow'\n")
    with pytest.raises(ValueError, match="unknown keys"):
        load_params(bad)
    short = tmp_path / "short.toml"
    short.write_text(load_params("bluerov2").to_toml().replace("cob = [0.0, 0.0, -0.015]", "cob = [0.0, 0.0]"))
    with pytest.raises(ValueError, match="cob needs 3"):
        load_params(short)
    truncated = tmp_path / "truncated.toml"
    truncated.write_text(load_params("bluerov2").to_toml()[:200])
    with pytest.raises(ValueError, match="bad vehicle parameter file"):
        load_params(truncated)


def test_randomised_stays_within_the_published_sets() -> None:
    base = load_params("bluerov2")
    a, b = load_params("heavy_vonbenzon2022"), load_params("heavy_wu2018")
    rng = np.random.default_rng(7)
    thrust = []
    for _ in range(20):
        r = base.randomised(rng)
        thrust.append(r.thrust_scale)
        assert abs(r.mass / base.mass - 1) <= 0.03
        assert abs(r.net_buoyancy - base.net_buoyancy) <= 0.005 * base.buoyancy + 1e-9
        for field in ("added_mass", "linear_damping", "quadratic_damping"):
            for x, lo, hi in zip(getattr(r, field), getattr(a, field), getattr(b, field), strict=True):
                assert min(lo, hi) - 1e-12 <= x <= max(lo, hi) + 1e-12
    assert 0.9 <= min(thrust) < 1.0 < max(thrust) <= 1.1
    assert base.randomised(np.random.default_rng(1)) == base.randomised(np.random.default_rng(1))


def test_pilot_profiles_and_modes() -> None:
    assert set(PROFILES) >= {"hover", "descend", "yaw", "transit", "mission"}
    assert MODE_NUMBERS["MANUAL"] == 19 and MODE_NUMBERS["ALT_HOLD"] == 2 and MODE_NUMBERS["STABILIZE"] == 0
    mode, rc = profile("transit")(10.0)
    assert mode == "ALT_HOLD" and rc[4] > 1500
    with pytest.raises(ValueError, match="unknown pilot profile"):
        profile("barrel_roll")


def test_alt_hold_holds_depth_and_heading_on_a_mission() -> None:
    sim = Simulation("bluerov2", pilot="hover", seed=3)
    samples = list(sim.run(40.0))
    assert max(abs(s.true.depth - 5.0) for s in samples) < 0.1
    assert max(abs(s.true.yaw) for s in samples) < math.radians(3.0)


def test_a_seed_makes_a_run_repeatable() -> None:
    def run(seed: int) -> list[float]:
        return [s.measured.depth for s in Simulation("bluerov2", pilot="mission", seed=seed).run(5.0)]

    assert run(4) == run(4)
    assert run(4) != run(5)


def test_disarmed_outputs_are_neutral() -> None:
    sim = Simulation("bluerov2", pilot=None, armed=False)
    sim.command("STABILIZE", (1500, 1500, 1500, 1500, 1900, 1500))
    assert all(s.servo == (1500.0,) * 6 for s in sim.run(1.0))
    sim.command(armed=True)
    assert list(sim.run(0.1))[-1].servo[0] < 1110.0  # full forward, trimmed by the yaw hold


def test_a_reversed_motor_mirrors_its_output_and_flies_the_same(tmp_path: Path) -> None:
    params = load_params("bluerov2")
    reversed_ = dataclasses.replace(params, motor_direction=(-1.0, -1.0, 1.0, 1.0, -1.0, 1.0))
    path = tmp_path / "reversed.toml"
    reversed_.save(path)
    assert load_params(path) == reversed_
    runs = []
    for p in (params, reversed_):
        sim = Simulation(p, pilot=None, noise=QUIET)
        sim.command("STABILIZE", (1500, 1500, 1450, 1600, 1700, 1450), armed=True)
        runs.append(list(sim.run(10.0))[-1])
    normal, mirrored = runs
    for i, d in enumerate(reversed_.motor_direction):
        expected = normal.servo[i] if d > 0 else 3000.0 - normal.servo[i]
        assert mirrored.servo[i] == pytest.approx(expected, abs=40.0)  # the T200's asymmetry shifts the trim
    assert mirrored.true.u == pytest.approx(normal.true.u, rel=0.1)
    assert mirrored.true.u > 0.3
    with pytest.raises(ValueError, match="motor_direction needs 6"):
        dataclasses.replace(params, motor_direction=(1.0, -1.0))
    with pytest.raises(ValueError, match="each 1 or -1"):
        dataclasses.replace(params, motor_direction=(1.0, 0.5, 1.0, 1.0, 1.0, 1.0))
