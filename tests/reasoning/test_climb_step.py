"""Whether the reported climb rate stepped, as a reading does, or built up, as a vehicle's speed does
(aura.reasoning.climb_step)."""

from collections.abc import Callable, Iterable

import msgspec
import pytest

from aura import reasoning
from aura.common.schemas import Anomaly, Reading, Telemetry
from aura.common.taxonomy import load_taxonomy
from aura.lab.fakes.samples import build
from aura.reasoning.climb_step import climb_step
from aura.reasoning.clues import cues

FirstRaised = Callable[[str, str, Iterable[int], str], Anomaly]  # the fixture of tests/reasoning/conftest.py


def _sample(t: float, climb: float) -> Telemetry:
    return Telemetry(t=t, values={"climb": Reading(value=climb, msg="VFR_HUD", field="climb", unit="m/s")})


def _climbing(real: Callable[[float], float], period: float = 0.1, twin: bool = True) -> Anomaly:
    """The twin holds its depth; the vehicle's climb reading is `real(t - onset)`, sampled every `period` s."""
    base = build([("climb", 0.0, -0.1, 1.0)])
    count = int(2.3 / period) + 1
    times = [base.onset_t - 2.0 + period * i for i in range(count)]
    return msgspec.structs.replace(base, window_real=[_sample(t, real(t - base.onset_t)) for t in times],
                                   window_twin=[_sample(t, 0.0) for t in times] if twin else [])


def test_a_reading_that_steps_at_once_is_stepped() -> None:
    stepped, built = climb_step(_climbing(lambda s: -0.12 * (s >= 0.0)))
    assert stepped == pytest.approx(1.0)
    assert built == 0.0
    assert climb_step(_climbing(lambda s: 0.08 * (s >= -0.05)))[0] == pytest.approx(1.0)  # either sign


def test_a_speed_that_builds_over_samples_is_built() -> None:
    stepped, built = climb_step(_climbing(lambda s: -max(0.0, min(0.3, 0.4 * (s + 0.3)))))  # 0.4 m/s² from -0.3 s
    assert stepped == 0.0
    assert built == pytest.approx(1.0)


def test_one_noisy_sample_makes_no_step() -> None:
    # a slow build with one sample 0.12 m/s off: the step must hold into the next sample to count
    def noisy(s: float) -> float:
        return -max(0.0, 0.25 * (s + 0.4)) - (0.12 if abs(s) < 0.01 else 0.0)

    assert climb_step(_climbing(noisy))[0] == 0.0


def test_too_small_a_change_a_slow_stream_or_no_twin_says_nothing() -> None:
    assert climb_step(_climbing(lambda s: -0.03 * (s >= 0.0))) == (0.0, 0.0)  # within the reading's noise
    assert climb_step(_climbing(lambda s: -0.12 * (s >= 0.0), period=0.25)) == (0.0, 0.0)  # no two samples close
    assert climb_step(_climbing(lambda s: -0.12 * (s >= 0.0), twin=False)) == (0.0, 0.0)
    assert climb_step(build([("climb", 0.0, -0.1, 1.0)])) == (0.0, 0.0)


def test_the_cues_carry_it() -> None:
    read = cues(_climbing(lambda s: -0.12 * (s >= 0.0)))
    assert read["climb_stepped"] == pytest.approx(1.0)
    assert read["climb_built"] == 0.0


@pytest.fixture(scope="module")
def stabilize_events(first_raised: FirstRaised) -> dict[str, Anomaly]:
    """A weight change and a depth drift reading deeper in the yaw profile (STABILIZE: nothing holds the depth, so
    the outputs do not move for either), each the first residual event of a few dives; development seeds."""
    return {"buoyancy_loss": first_raised("buoyancy_loss:mass=0.6", "yaw", range(73001, 73006), "residual"),
            "depth_sensor_drift": first_raised("depth_sensor_drift:rate=-0.12", "yaw", range(73011, 73016),
                                               "residual")}


@pytest.mark.slow
def test_in_stabilize_the_drift_steps_the_climb_and_the_weight_builds_it(stabilize_events: dict[str, Anomaly]) -> None:
    """Both sink the reported depth with the vertical outputs unmoved; the reading's climb steps at once, the heavier
    vehicle's builds, and the rules tell them apart."""
    heavier, drift = cues(stabilize_events["buoyancy_loss"]), cues(stabilize_events["depth_sensor_drift"])
    assert drift["climb_stepped"] > 0.5 > heavier["climb_stepped"]
    assert heavier["climb_built"] > 0.5 > drift["climb_built"]
    taxonomy = load_taxonomy()
    for label, anomaly in stabilize_events.items():
        assert reasoning.rank(anomaly, taxonomy)[0].label == label
