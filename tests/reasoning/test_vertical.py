"""Whether the vehicle moved against its vertical outputs' step (aura.reasoning.vertical)."""

from collections.abc import Callable, Iterable

import msgspec
import pytest

from aura import reasoning
from aura.common.schemas import Anomaly, Reading, Telemetry
from aura.common.taxonomy import load_taxonomy
from aura.lab.fakes.samples import build
from aura.reasoning.clues import cues
from aura.reasoning.vertical import climb_departure, lift_against

FirstRaised = Callable[[str, str, Iterable[int], str], Anomaly]  # the fixture of tests/reasoning/conftest.py


def _sample(t: float, vd: float) -> Telemetry:
    return Telemetry(t=t, values={"vd": Reading(value=vd, msg="GLOBAL_POSITION_INT", field="vz", unit="m/s")})


def _moved(climb: float) -> Anomaly:
    """The twin holds its depth; from onset the vehicle climbs at `climb` m/s (up positive) against it."""
    base = build([("depth", 0.0, 0.1, 1.0)])
    times = [base.onset_t - 2.0 + 0.1 * i for i in range(25)]
    real = [_sample(t, -climb * (t >= base.onset_t)) for t in times]
    twin = [_sample(t, 0.0) for t in times]
    return msgspec.structs.replace(base, window_real=real, window_twin=twin)


def test_the_climb_is_read_against_the_twin_since_before_onset() -> None:
    assert climb_departure(_moved(-0.1)) == pytest.approx(-0.1)
    assert climb_departure(_moved(0.05)) == pytest.approx(0.05)
    assert climb_departure(build([("depth", 0.0, 0.1, 1.0)])) is None


def test_a_vehicle_sinking_under_outputs_pushing_up_moves_against_them() -> None:
    assert lift_against(_moved(-0.05), 40.0, 1.0) == (1.0, 0.0)  # heavier: sinks, held up
    assert lift_against(_moved(0.05), -40.0, 1.0) == (1.0, 0.0)  # lighter: rises, held down
    assert lift_against(_moved(0.05), 40.0, 1.0) == (0.0, 1.0)  # goes where it is pushed: a reading followed
    assert lift_against(_moved(0.0), 40.0, 0.5) == (0.0, 0.5)  # does not move: the same, scaled by the push


def _read(climb: Callable[[float], float]) -> Anomaly:
    """The twin holds its depth; from onset the climb reading (VFR_HUD) is `climb(t - onset)` and GLOBAL_POSITION_INT's
    vertical speed its negative, one estimate as ArduSub sends it."""
    base = build([("depth", 0.0, 0.1, 1.0)])
    times = [base.onset_t - 2.0 + 0.1 * i for i in range(23)]

    def sample(t: float, c: float) -> Telemetry:
        return Telemetry(t=t, values={"climb": Reading(value=c, msg="VFR_HUD", field="climb", unit="m/s"),
                                      "vd": Reading(value=-c, msg="GLOBAL_POSITION_INT", field="vz", unit="m/s")})

    return msgspec.structs.replace(base, window_real=[sample(t, climb(t - base.onset_t)) for t in times],
                                   window_twin=[sample(t, 0.0) for t in times])


def test_a_climb_that_stepped_is_a_readings_and_says_nothing_of_a_weight() -> None:
    # a reading drifting deeper: the climb steps at once by its rate, the outputs push up to follow it
    assert lift_against(_read(lambda s: -0.12 * (s >= 0.0)), 40.0, 1.0) == (0.0, 0.0)
    # a heavier vehicle: the same sink built over samples is the vehicle's own, against the outputs' push
    against, unopposed = lift_against(_read(lambda s: -max(0.0, min(0.12, 0.4 * (s + 0.3)))), 40.0, 1.0)
    assert against == pytest.approx(1.0)
    assert unopposed == 0.0


def test_no_push_or_no_window_says_nothing() -> None:
    assert lift_against(_moved(-0.05), 0.0, 0.0) == (0.0, 0.0)
    assert lift_against(build([("depth", 0.0, 0.1, 1.0)]), 40.0, 1.0) == (0.0, 0.0)


@pytest.fixture(scope="module")
def held_events(first_raised: FirstRaised) -> dict[str, Anomaly]:
    """A weight change and a depth drift in a hover, each the first of a few dives that the outputs test raised (a
    residual can come first: the drift shows in climb, the weight in the vertical speed); development seeds."""
    return {"buoyancy_loss": first_raised("buoyancy_loss:mass=0.5", "hover", range(52005, 52025), "outputs"),
            "depth_sensor_drift": first_raised("depth_sensor_drift:rate=-0.12", "hover", range(52055, 52060),
                                               "outputs")}


@pytest.mark.slow
def test_the_simulators_weight_change_and_depth_drift_part_on_the_outputs_step(held_events: dict[str, Anomaly]) -> None:
    """Both step the vertical outputs up under held sticks and, as ArduSub's vertical speed follows the depth
    reading, both read as sinking against the step; the heavier vehicle's climb built up, the reading's stepped, and
    the rules tell them apart."""
    heavier, drift = cues(held_events["buoyancy_loss"]), cues(held_events["depth_sensor_drift"])
    assert heavier["lift_up"] > 0.5 and drift["lift_up"] > 0.5
    assert heavier["lift_against"] > 0.5 > heavier["lift_unopposed"]
    assert heavier["climb_built"] > 0.5 > heavier["climb_stepped"]
    assert drift["climb_stepped"] > 0.5 > drift["climb_built"]
    taxonomy = load_taxonomy()
    for label, anomaly in held_events.items():
        assert reasoning.rank(anomaly, taxonomy)[0].label == label
