"""Whether the climb reading parts from the vehicle's own vertical velocity, as only a drifting sensor's does
(aura.reasoning.climb_source)."""

import random
from collections.abc import Callable, Iterable

import msgspec
import pytest

from aura import reasoning
from aura.common.schemas import Anomaly, Reading, Telemetry
from aura.common.taxonomy import load_taxonomy
from aura.lab.fakes.samples import build
from aura.reasoning.climb_source import climb_source
from aura.reasoning.clues import cues

FirstRaised = Callable[[str, str, Iterable[int], str], Anomaly]  # the fixture of tests/reasoning/conftest.py


def _sample(t: float, climb: float, vd: float | None) -> Telemetry:
    values = {"climb": Reading(value=climb, msg="VFR_HUD", field="climb", unit="m/s")}
    if vd is not None:
        values["vd"] = Reading(value=vd, msg="GLOBAL_POSITION_INT", field="vz", unit="m/s")
    return Telemetry(t=t, values=values)


def _moving(speed: Callable[[float], float], drift: Callable[[float], float], noise: float = 0.03,
            seed: int = 1) -> Anomaly:
    """The twin holds its depth; the vehicle climbs at `speed(t - onset)` (up positive), its climb reading carries
    `drift(t - onset)` besides, and each source has its own noise (`noise` m/s; 0: one estimate reported twice)."""
    rng = random.Random(seed)
    base = build([("climb", 0.0, -0.1, 1.0)])
    times = [base.onset_t - 3.0 + 0.1 * i for i in range(33)]
    real = []
    for t in times:
        s = t - base.onset_t
        climb = speed(s) + drift(s) + rng.gauss(0.0, noise / 3.0)
        real.append(_sample(t, climb, -(speed(s) + rng.gauss(0.0, noise)) if noise else -climb))
    return msgspec.structs.replace(base, window_real=real, window_twin=[_sample(t, 0.0, 0.0) for t in times])


def _rises(s: float) -> float:  # a lighter vehicle from 0.3 s before onset: 0.6 m/s² up to 0.2 m/s
    return max(0.0, min(0.2, 0.6 * (s + 0.3)))


def test_a_drifting_reading_parts_from_the_vehicles_velocity() -> None:
    for rate in (0.08, 0.1, -0.15):
        apart, shared = climb_source(_moving(lambda s: 0.0, lambda s, r=rate: r * (s >= -0.3)))
        assert apart == pytest.approx(1.0), rate
        assert shared == 0.0
    # the taxonomy's smallest drift counts in part on this noise; under three times it, not at all
    assert 0.0 < climb_source(_moving(lambda s: 0.0, lambda s: 0.05 * (s >= -0.3)))[0] < 1.0
    assert climb_source(_moving(lambda s: 0.0, lambda s: 0.05 * (s >= -0.3), noise=0.09))[0] == 0.0
    # begun before the window, the reading carries its rate all along: still apart
    assert climb_source(_moving(lambda s: 0.0, lambda s: 0.1))[0] == pytest.approx(1.0)


def test_a_vehicle_that_moves_moves_both() -> None:
    apart, shared = climb_source(_moving(_rises, lambda s: 0.0))
    assert apart == 0.0
    assert shared == pytest.approx(1.0)
    sinks = climb_source(_moving(lambda s: -_rises(s), lambda s: 0.0))  # either way
    assert sinks == (0.0, pytest.approx(1.0))


def test_a_depth_hold_that_follows_the_reading_parts_them_too() -> None:
    # a reading drifting shallower by 0.1 m/s in depth hold: the controller holds the reading, so the vehicle sinks
    # at the drift's rate; the climb reading stays near the twin's, the vehicle's own velocity does not
    apart, shared = climb_source(_moving(lambda s: -0.1 * (s >= -0.2), lambda s: 0.1 * (s >= -0.3)))
    assert apart == pytest.approx(1.0)
    assert shared == 0.0


def test_one_estimate_reported_twice_says_nothing() -> None:
    # ArduSub's EKF gives both from one state: nothing can part them, and neither cue may speak
    assert climb_source(_moving(lambda s: 0.0, lambda s: 0.1 * (s >= -0.3), noise=0.0)) == (0.0, 0.0)
    assert climb_source(_moving(_rises, lambda s: 0.0, noise=0.0)) == (0.0, 0.0)


def test_too_little_a_climb_or_window_says_nothing() -> None:
    assert climb_source(_moving(lambda s: 0.0, lambda s: 0.0)) == (0.0, 0.0)  # nothing moved
    assert climb_source(_moving(lambda s: 0.02 * (s >= 0.0), lambda s: 0.01)) == (0.0, 0.0)  # within the noise
    assert climb_source(build([("climb", 0.0, -0.1, 1.0)])) == (0.0, 0.0)  # no window
    no_vd = _moving(lambda s: 0.0, lambda s: 0.1)
    no_vd = msgspec.structs.replace(no_vd, window_real=[_sample(tm.t, tm.values["climb"].value, None)
                                                        for tm in no_vd.window_real])
    assert climb_source(no_vd) == (0.0, 0.0)


def test_the_cues_carry_it_and_a_stored_case_keeps_it() -> None:
    read = cues(_moving(lambda s: 0.0, lambda s: 0.1 * (s >= -0.3)))
    assert read["climb_apart"] == pytest.approx(1.0)
    assert read["climb_shared"] == 0.0
    assert {"climb_apart", "climb_shared"} <= reasoning.WINDOW_CUES


@pytest.fixture(scope="module")
def events(first_raised: FirstRaised) -> dict[str, Anomaly]:
    """A depth drift reading deeper and a heavier vehicle in a hover (ALT_HOLD), a drift reading shallower and a
    lighter vehicle in the yaw profile (STABILIZE), each the first residual event of a few dives; development seeds."""
    return {"drift_deeper": first_raised("depth_sensor_drift:rate=-0.1", "hover", range(74001, 74006), "residual"),
            "heavier": first_raised("buoyancy_loss:mass=0.6", "hover", range(74011, 74016), "residual"),
            "drift_shallower": first_raised("depth_sensor_drift:rate=0.12", "yaw", range(74021, 74026), "residual"),
            "lighter": first_raised("ballast_lost:mass=0.8", "yaw", range(74031, 74036), "residual")}


@pytest.mark.slow
def test_in_the_simulator_a_drift_parts_them_and_a_weight_moves_both(events: dict[str, Anomaly]) -> None:
    """Flown as the bench flies them: the drifts part the two sources, the weight changes move both; the rules name
    each drift (a deeper reading no longer reads as a heavier vehicle), and the lighter vehicle, a cause the taxonomy
    lacks, is no longer read as a drifting sensor."""
    found = {name: cues(a) for name, a in events.items()}
    for name in ("drift_deeper", "drift_shallower"):
        assert found[name]["climb_apart"] > 0.8 > found[name]["climb_shared"], name
    for name in ("heavier", "lighter"):
        assert found[name]["climb_shared"] > 0.8 > found[name]["climb_apart"], name
    taxonomy = load_taxonomy()
    ranked = {name: reasoning.rank(a, taxonomy) for name, a in events.items()}
    assert ranked["drift_deeper"][0].label == "depth_sensor_drift"
    assert ranked["drift_shallower"][0].label == "depth_sensor_drift"
    assert ranked["heavier"][0].label == "buoyancy_loss"
    assert reasoning.belief_of(ranked["lighter"])["depth_sensor_drift"] < 0.5
