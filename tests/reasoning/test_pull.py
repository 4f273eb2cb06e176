"""Whether the vehicle was slowed along its own way, as a drag does, or pushed off it, as a current or a tether does
(aura.reasoning.pull)."""

from collections.abc import Callable, Iterable

import msgspec
import pytest

from aura import reasoning
from aura.common.schemas import Anomaly, HeldVelocity, Reading, Telemetry
from aura.common.taxonomy import load_taxonomy
from aura.lab.fakes.samples import build
from aura.reasoning.clues import WINDOW_CUES, cues
from aura.reasoning.pull import pull, way_and_change

FirstRaised = Callable[[str, str, Iterable[int], str], Anomaly]  # the fixture of tests/reasoning/conftest.py


def _sample(t: float, v: tuple[float, float, float]) -> Telemetry:
    return Telemetry(t=t, values={name: Reading(value=x, msg="GLOBAL_POSITION_INT", field=name, unit="m/s")
                                  for name, x in zip(("vn", "ve", "vd"), v, strict=True)})


def _flown(real: Callable[[float], tuple[float, float, float]], twin: tuple[float, float, float]) -> Anomaly:
    """The twin keeps `twin`; the vehicle flies `real(t - onset)`, sampled at 10 Hz from 2 s before onset."""
    base = build([("groundspeed", 0.5, 0.3, 1.0)])
    times = [base.onset_t - 2.0 + 0.1 * i for i in range(24)]
    return msgspec.structs.replace(base, window_real=[_sample(t, real(t - base.onset_t)) for t in times],
                                   window_twin=[_sample(t, twin) for t in times])


def _held(before: tuple[float, float], now: tuple[float, float]) -> Anomaly:
    return msgspec.structs.replace(build([("groundspeed", 0.5, 0.3, 1.0)]), test="hold", held=HeldVelocity(
        surge_before=before[0], sway_before=before[1], surge_now=now[0], sway_now=now[1]))


def test_a_loss_of_the_vehicles_own_way_is_slowed() -> None:
    # north at 0.6 m/s, losing 0.2 of it from onset: what line on the frame does
    slowed, pushed = pull(_flown(lambda s: (0.6 - 0.2 * (s >= 0.0), 0.0, 0.0), (0.6, 0.0, 0.0)))
    assert slowed == pytest.approx(1.0)
    assert pushed == 0.0
    assert pull(_held((0.6, 0.0), (0.42, 0.01))) == pytest.approx((1.0, 0.0))


def test_a_push_across_the_way_ahead_or_from_rest_is_pushed() -> None:
    across = pull(_flown(lambda s: (0.6, 0.25 * (s >= 0.0), 0.0), (0.6, 0.0, 0.0)))
    ahead = pull(_held((0.5, 0.0), (0.7, 0.0)))
    at_rest = pull(_flown(lambda s: (-0.3 * (s >= 0.0), 0.0, 0.0), (0.0, 0.0, 0.0)))
    for slowed, pushed in (across, ahead, at_rest):
        assert pushed == pytest.approx(1.0)
        assert slowed == 0.0


def test_more_than_a_drag_can_take_is_pushed() -> None:
    # carried backwards (a current head-on stronger than the vehicle's way): no drag stops a vehicle, let alone turns it
    slowed, pushed = pull(_held((0.6, 0.0), (-0.1, 0.0)))
    assert pushed == pytest.approx(1.0)
    assert 0.0 < slowed < 1.0  # most of it is still a loss along the way


def test_the_pilots_own_change_is_taken_off() -> None:
    # the pilot stops: the vehicle and the twin slow alike, and nothing is left to read
    def stopping(s: float) -> tuple[float, float, float]:
        return (0.6 - 0.4 * (s >= 0.0), 0.0, 0.0)

    base = _flown(stopping, (0.0, 0.0, 0.0))
    anomaly = msgspec.structs.replace(base, window_twin=[_sample(tm.t, (tm.get("vn") or 0.0, 0.0, 0.0))
                                                         for tm in base.window_real])
    assert pull(anomaly) == (0.0, 0.0)


def test_too_small_a_change_or_no_window_says_nothing() -> None:
    assert pull(_flown(lambda s: (0.6 - 0.04 * (s >= 0.0), 0.0, 0.0), (0.6, 0.0, 0.0))) == (0.0, 0.0)
    assert pull(build([("groundspeed", 0.5, 0.3, 1.0)])) == (0.0, 0.0)
    assert way_and_change(build([("groundspeed", 0.5, 0.3, 1.0)])) is None


def test_the_cues_carry_it_as_window_cues() -> None:
    read = cues(_held((0.6, 0.0), (0.42, 0.0)))
    assert read["way_slowed"] == pytest.approx(1.0)
    assert read["way_pushed"] == 0.0
    assert {"way_slowed", "way_pushed"} <= WINDOW_CUES


@pytest.fixture(scope="module")
def flown(first_raised: FirstRaised) -> dict[str, Anomaly]:
    """Line on the frame in transit and a current across a hovering vehicle, each the first event its test raised
    among a few dives; development seeds."""
    return {"entanglement_drag": first_raised("entanglement_drag:factor=3.0", "transit", range(74001, 74006), "hold"),
            "water_current": first_raised("water_current:speed=0.4,direction=90", "hover", range(74011, 74016),
                                          "residual")}


@pytest.mark.slow
def test_in_the_simulator_the_drag_slows_and_the_current_pushes(flown: dict[str, Anomaly]) -> None:
    drag, current = cues(flown["entanglement_drag"]), cues(flown["water_current"])
    assert drag["way_slowed"] > 0.5 > drag["way_pushed"]
    assert current["way_pushed"] > 0.5 > current["way_slowed"]
    belief = reasoning.belief_of(reasoning.rank(flown["water_current"], load_taxonomy()))
    assert belief["entanglement_drag"] < 0.05  # no drag moves a vehicle at rest
