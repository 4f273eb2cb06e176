"""InjectedFault models as units: parsing, the effects each produces, and what each does to the vehicle."""

import math

import numpy as np
import pytest

from aura.common.taxonomy import load_taxonomy
from aura.common.thruster import draw
from aura.common.vehicle import GRAVITY, load_params
from aura.common.vehicle.model import TrueState
from aura.sim.faults import FAULT_PARAMETERS, OUTSIDE_TAXONOMY, FaultSet, parse_fault
from aura.sim.sensors import QUIET, Noise, Sensors
from aura.sim.simulation import Simulation

PARAMS = load_params("bluerov2")
LEVEL = TrueState(0, 0, 5, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)


def effects(*specs: str, t: float = 100.0, yaw: float = 0.0):  # type: ignore[no-untyped-def]
    return FaultSet.parse(specs, PARAMS, onset=10.0).effects(t, yaw)


def test_every_fault_is_in_the_taxonomy_but_those_left_for_the_operator_to_name() -> None:
    labels = set(load_taxonomy().faults)
    assert set(FAULT_PARAMETERS) - OUTSIDE_TAXONOMY <= labels
    assert set(FAULT_PARAMETERS) >= OUTSIDE_TAXONOMY and not OUTSIDE_TAXONOMY & labels


def test_parse_defaults_onset_and_errors() -> None:
    f = parse_fault("thruster_degradation:thruster=2", onset=30.0, n_thrusters=6)
    assert f.params == {"thruster": 2.0, "efficiency": 0.5} and f.onset == 30.0
    assert parse_fault("buoyancy_loss:mass=0.5,at=12").onset == 12.0
    assert parse_fault("tether_snag:reference=world").params["reference"] == "world"
    for spec, message in [
        ("gremlins", "unknown fault"),
        ("thruster_failure", "needs thruster"),
        ("thruster_failure:thruster=7", "thruster must be 1..6"),
        ("thruster_failure:thruster=two", "not a number"),
        ("thruster_degradation:thruster=1,efficiency=1.5", "within 0..1"),
        ("payload_shift:roll=75", "60 degrees"),
        ("water_current:speed=nan", "finite"),
        ("tether_snag:reference=sideways", "one of body, world"),
        ("entanglement_drag:colour=red", "bad parameter"),
    ]:
        with pytest.raises(ValueError, match=message):
            parse_fault(spec, n_thrusters=6)


def test_nothing_acts_before_onset() -> None:
    e = effects("thruster_failure:thruster=3", "water_current", t=5.0)
    assert e.thruster_gain == [1.0] * 6 and e.current == (0.0, 0.0, 0.0) and e.active == ()


def test_effects_of_each_fault() -> None:
    assert effects("thruster_failure:thruster=3").thruster_gain == [1, 1, 0, 1, 1, 1]
    assert effects("thruster_degradation:thruster=1,efficiency=0.5").thruster_gain[0] == 0.5
    assert effects("entanglement_drag:factor=1.5").drag_factor == 1.5
    assert effects("buoyancy_loss:mass=0.3").buoyancy_delta == pytest.approx(-0.3 * GRAVITY)
    assert effects("ballast_lost:mass=0.4").buoyancy_delta == pytest.approx(0.4 * GRAVITY)
    assert effects("magnetic_interference:bias=20").heading_bias == pytest.approx(math.radians(20))
    cn, ce, cd = effects("water_current:speed=0.2,direction=90").current
    assert (cn, ce, cd) == pytest.approx((0.0, 0.2, 0.0))
    ox, oy, _ = effects("payload_shift:roll=10").com_offset
    assert ox == 0.0 and oy > 0.0  # weight moved to starboard lists to starboard (positive roll)
    ox, _, _ = effects("payload_shift:pitch=10").com_offset
    assert ox < 0.0  # weight moved aft: nose up
    tether = effects("tether_snag:force=20,azimuth=180", yaw=math.pi / 2).tether
    assert tether is not None
    # The anchor is behind a vehicle facing east: the pull is westward.
    assert tether.world_force((0.0, 0.0, 5.0)) == pytest.approx((0.0, -20.0, 0.0), abs=1e-9)
    stiff = effects("tether_snag:force=20,stiffness=10,reference=world,azimuth=0").tether
    assert stiff is not None
    stiff.world_force((0.0, 0.0, 5.0))
    assert stiff.world_force((-1.0, 0.0, 5.0))[0] == pytest.approx(30.0)  # 1 m further from the anchor


def test_sensor_faults_bend_the_measurements_not_the_state() -> None:
    sensors = Sensors(np.random.default_rng(0), QUIET)
    e = effects("magnetic_interference:bias=20", "depth_sensor_drift:rate=0.05")
    m = sensors.measure(LEVEL, 30.0, 15.8, e)
    assert math.degrees(m.yaw) == pytest.approx(20.0) and m.r == 0.0
    assert m.depth == pytest.approx(5.0 - 0.05 * 20.0)
    assert m.climb == pytest.approx(0.05)
    # a reading drifting deeper reads as a sink, as the climb an autopilot derives from its depth sensor does
    deeper = sensors.measure(LEVEL, 30.0, 15.8, effects("depth_sensor_drift:rate=-0.05"))
    assert deeper.depth == pytest.approx(5.0 + 0.05 * 20.0) and deeper.climb == pytest.approx(-0.05)
    assert sensors.measure(LEVEL, 5.0, 15.8, effects("depth_sensor_drift:rate=-0.05")).climb == 0.0  # before onset


def run_with(fault: str, mode: str, rc: tuple[float, ...], seconds: float = 20.0):  # type: ignore[no-untyped-def]
    sim = Simulation("bluerov2", pilot=None, faults=[fault] if fault else [], fault_at=0.0, noise=QUIET)
    sim.command(mode, rc, armed=True)
    return list(sim.run(seconds))


FORWARD = (1500, 1500, 1500, 1500, 1800, 1500)


def test_a_dead_thruster_turns_a_manual_vehicle_and_unbalances_a_stabilised_one() -> None:
    healthy = run_with("", "MANUAL", FORWARD, 8.0)[-1]
    dead = run_with("thruster_failure:thruster=1", "MANUAL", FORWARD, 8.0)[-1]
    assert abs(healthy.true.yaw) < 1e-3 < math.radians(15.0) < abs(dead.true.yaw)
    assert dead.servo[:4] == healthy.servo[:4]  # MANUAL: the outputs stay what was commanded
    held = run_with("thruster_failure:thruster=1", "STABILIZE", FORWARD, 8.0)
    assert abs(held[-1].true.yaw) < math.radians(15.0)
    s = held[-1].servo
    assert abs(s[0] - s[1]) > 20 or abs(s[2] - s[3]) > 20  # the controller compensates


def test_the_battery_current_lacks_a_dead_thrusters_draw_and_reads_through_the_sensor() -> None:
    healthy = run_with("", "MANUAL", FORWARD, 4.0)[-1]
    dead = run_with("thruster_failure:thruster=1", "MANUAL", FORWARD, 4.0)[-1]
    weak = run_with("thruster_degradation:thruster=1,efficiency=0.5", "MANUAL", FORWARD, 4.0)[-1]
    assert healthy.current == pytest.approx(draw(healthy.servo, healthy.voltage), rel=1e-6)
    for sample, share in ((dead, 1.0), (weak, 0.5)):
        own = draw(sample.servo[:1], sample.voltage)  # thruster 1's draw at its output, by the table
        assert own > 2.0
        assert sample.current == pytest.approx(draw(sample.servo, sample.voltage) - share * own, rel=1e-6)
    # QUIET: the sensor reads the electronics' draw on top of the thrusters' and nothing else.
    assert healthy.measured.current == pytest.approx(QUIET.electronics + healthy.current)


def test_the_current_sensor_has_a_noise_stream_of_its_own() -> None:
    noisy = Sensors(np.random.default_rng(3))
    plain = Sensors(np.random.default_rng(3))
    e = effects()
    a = [noisy.measure(LEVEL, 1.0, 15.8, e, current=10.0) for _ in range(200)]
    b = [plain.measure(LEVEL, 1.0, 15.8, e) for _ in range(200)]
    assert [m.roll for m in a] == [m.roll for m in b]  # measuring the current moves no other sensor's noise
    readings = np.array([m.current for m in a])
    gain = (readings.mean() - Noise().electronics) / 10.0
    assert abs(gain - 1.0) <= Noise().current_gain + 0.01  # the unit's calibration, within its tolerance
    assert readings.std() == pytest.approx(Noise().current, rel=0.2)


def test_lost_buoyancy_holds_the_verticals_off_neutral_in_alt_hold() -> None:
    nominal = run_with("", "ALT_HOLD", (1500.0,) * 6, 30.0)[-1]
    heavy = run_with("buoyancy_loss:mass=0.3", "ALT_HOLD", (1500.0,) * 6, 30.0)[-1]
    assert heavy.servo[4] < nominal.servo[4] - 20  # more upward thrust: outputs below neutral
    assert abs(heavy.true.depth - 5.0) < 0.2


def test_a_lost_ballast_weight_holds_the_verticals_the_other_way() -> None:
    nominal = run_with("", "ALT_HOLD", (1500.0,) * 6, 30.0)[-1]
    light = run_with("ballast_lost:mass=0.3", "ALT_HOLD", (1500.0,) * 6, 30.0)[-1]
    assert light.servo[4] > nominal.servo[4] + 20  # thrust downward now: outputs above neutral
    assert abs(light.true.depth - 5.0) < 0.2
    with pytest.raises(ValueError, match="non-negative"):
        parse_fault("ballast_lost:mass=-1")


def test_current_tether_and_drag_change_the_motion() -> None:
    current = run_with("water_current:speed=0.2,direction=90", "MANUAL", (1500.0,) * 6)[-1]
    assert current.true.ve == pytest.approx(0.2, abs=0.02)
    snag = run_with("tether_snag:force=20,azimuth=180", "MANUAL", (1500.0,) * 6, 5.0)[-1]
    assert snag.true.vn < -0.1
    fast = run_with("", "MANUAL", FORWARD)[-1].true.u
    draggy = run_with("entanglement_drag:factor=1.5", "MANUAL", FORWARD)[-1].true.u
    assert draggy < 0.9 * fast


def test_depth_drift_sinks_an_alt_hold_vehicle() -> None:
    end = run_with("depth_sensor_drift:rate=0.05", "ALT_HOLD", (1500.0,) * 6, 20.0)[-1]
    assert end.true.depth > 5.5
    assert abs(end.measured.depth - 5.0) < 0.2


def test_fault_spec_writes_what_parse_fault_reads_in_the_tables_order() -> None:
    from aura.sim.faults import fault_spec

    for name, params in FAULT_PARAMETERS.items():
        values = {k: (3 if k == "thruster" else v) for k, v in params.items() if v is not None or k == "thruster"}
        parsed = parse_fault(fault_spec(name, **values))
        assert parsed.name == name
        assert {k: parsed.params[k] for k in values} == values
    assert fault_spec("tether_snag", {"azimuth": 0}, elevation=12.5, azimuth=170.4, force=20) == \
        "tether_snag:force=20,azimuth=170,elevation=12.5"
    assert fault_spec("thruster_degradation", {"efficiency": 2}, thruster=2, efficiency=0.456) == \
        "thruster_degradation:thruster=2,efficiency=0.46"


def test_fault_spec_refuses_what_the_simulator_would_not_fly() -> None:
    from aura.sim.faults import fault_spec

    with pytest.raises(ValueError, match="unknown fault"):
        fault_spec("gremlins", force=1.0)
    with pytest.raises(ValueError, match="unknown parameter"):
        fault_spec("buoyancy_loss", weight=1.0)
    with pytest.raises(ValueError, match="thruster is required"):
        fault_spec("thruster_failure")
