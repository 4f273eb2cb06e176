"""The response test: under one held stick the vehicle answers it as much as its twin does for the same outputs."""

import math

import numpy as np
import pytest

from aura.common.channels import CHANNELS, PILOT_CHANNELS
from aura.common.schemas import Reading, Telemetry
from aura.services.detector.config import DetectorSettings
from aura.services.detector.residuals import default_channels
from aura.services.detector.response import (
    ResponseStats,
    ResponseTest,
    checked,
    fit_responses,
    held_axis,
    response_runs,
)

from .conftest import telemetry

DT = 0.1
THRESHOLD = DetectorSettings().response_threshold
CH = list(default_channels("vectored", "servo"))
# A development vehicle's turn as commissioning saw it (seed block 1007, vehicle 101790000, STABILIZE, yaw stick
# 1650): the fitted twin turns 0.443 rad/s, the vehicle 4.8% faster, the yaw-rate residual spreads 0.008 a sample.
TWIN_RATE = 0.443
GAIN = 0.048
NOISE = 0.008


def _turn(t: float, rng: np.random.Generator, *, answer: float = 1.0 + GAIN, yaw_us: float = 1650.0,
          forward_us: float = 1500.0) -> tuple[Telemetry, Telemetry, list[float]]:
    """A held turn: the twin's yaw rate, the vehicle's at `answer` x it (a dead thruster: 0.87), the residual vector."""
    real_rate = TWIN_RATE * answer + rng.normal(0.0, NOISE)
    twin = telemetry(t, {"yaw_rate": TWIN_RATE, "vn": 0.0, "ve": 0.0, "yaw": 1.0}, source="twin", mode="STABILIZE")
    real = telemetry(t, {"yaw_rate": real_rate, "vn": 0.0, "ve": 0.0, "yaw": 1.0}, mode="STABILIZE")
    for name in PILOT_CHANNELS:
        value = {"pilot_yaw": yaw_us, "pilot_forward": forward_us}.get(name, 1500.0)
        real.values[name] = Reading(value=value, msg="RC_CHANNELS", field=CHANNELS[name].field, unit="us")
    r = [math.nan] * len(CH)
    r[CH.index("yaw_rate")] = real_rate - TWIN_RATE
    r[CH.index("vn")] = r[CH.index("ve")] = 0.0
    return real, twin, r


def test_only_one_stick_held_off_neutral_names_an_axis() -> None:
    rng = np.random.default_rng(0)
    assert held_axis(_turn(0.0, rng)[0], 25.0, 1.0) == "yaw"
    assert held_axis(_turn(0.0, rng, yaw_us=1510.0)[0], 25.0, 1.0) is None  # inside the deadband: no command
    assert held_axis(_turn(0.0, rng, forward_us=1700.0)[0], 25.0, 1.0) is None  # a turn in a transit: two sticks


def test_a_nominal_turn_stays_below_and_a_dead_thruster_crosses_within_half_a_second() -> None:
    rng = np.random.default_rng(1)
    nominal = [_turn(i * DT, rng) for i in range(80)]
    stats = fit_responses(CH, [[(*s, 0.0) for s in nominal]], min_samples=50)
    assert set(stats) == {"yaw"}
    assert stats["yaw"].gain == pytest.approx(GAIN, abs=0.005)
    # the window mean of 5 samples of 0.008: about 0.0036
    assert 0.002 < stats["yaw"].sigma < 0.006
    test = ResponseTest(stats, CH)
    steps = [test.update(real, twin, r, 0.0) for real, twin, r in (_turn(8.0 + i * DT, rng) for i in range(300))]
    # silent until the window has filled past the settling; then below the threshold for 30 s of turn
    assert steps[:3] == [None] * 3
    zs = [s.z for s in steps if s is not None]
    assert len(zs) == 297 and max(abs(z) for z in zs) < THRESHOLD
    # thruster 1 stops: the vehicle turns 13% slower than its twin on the same outputs (seed 1007, the yaw profile)
    lost = [test.update(real, twin, r, 0.0) for real, twin, r in (_turn(38.0 + i * DT, rng, answer=0.87 * (1 + GAIN))
                                                                  for i in range(10))]
    crossed = [i for i, s in enumerate(lost) if s is not None and s.z > THRESHOLD]
    assert crossed and crossed[0] * DT <= 0.5
    step = lost[crossed[0]]
    assert step is not None and step.axis == "yaw" and step.contributions() == {"yaw_rate": 1.0}
    assert step.real < step.expected < step.twin * 1.1


def test_a_faster_answer_a_stick_change_and_a_second_stick_do_not_raise_it() -> None:
    rng = np.random.default_rng(2)
    test = ResponseTest({"yaw": ResponseStats(gain=GAIN, sigma=0.004)}, CH)
    faster = [test.update(*_turn(i * DT, rng, answer=1.2), 0.0) for i in range(30)]
    assert all(s is None or s.z < 0.0 for s in faster)  # pushed round: not a shortfall
    assert test.update(*_turn(3.0, rng, answer=0.5), 2.5) is None  # the stick moved 0.5 s ago: still settling
    assert test.update(*_turn(3.1, rng, answer=0.5, forward_us=1700.0), 0.0) is None


def test_the_held_out_check_widens_an_axis_its_logs_do_not_bear_out() -> None:
    rng = np.random.default_rng(3)
    held = [[(*_turn(i * DT, rng, answer=0.985 * (1 + GAIN)), 0.0) for i in range(40)]]  # 1.5% slower
    tight = {"yaw": ResponseStats(gain=GAIN, sigma=0.001)}
    got = checked(tight, CH, held, THRESHOLD)
    assert got["yaw"].widened > 1.0 and got["yaw"].sigma > 0.001
    assert checked({"yaw": ResponseStats(gain=GAIN, sigma=0.02)}, CH, held, THRESHOLD)["yaw"].widened == 1.0


@pytest.mark.slow
def test_on_the_simulator_a_dead_thruster_in_a_steady_turn_is_raised_and_nominal_turns_are_not() -> None:
    """A simulated vehicle (drawn away from the twin's model), its twin on its SERVO_OUTPUT_RAW: the response
    statistics from two minutes of its nominal yaw profile, then another nominal dive and a dead thruster in a turn,
    through the detector as a commissioned profile runs it (the shipped servo model with the statistics)."""
    import msgspec

    from aura.pipeline import Scenario, pairs
    from aura.services.detector.detector import Detector
    from aura.services.detector.model import default_model

    vehicle = Scenario(pilot="yaw", seed=311, vehicle_seed=312, twin={"input": "servo"}, link="model")
    stats = fit_responses(CH, response_runs([list(pairs(vehicle.with_(duration=120.0)))], CH))
    assert "yaw" in stats and stats["yaw"].sigma < 0.02
    model = msgspec.structs.replace(default_model("vectored", twin_mode="servo"), responses=stats)

    def fly(scenario: Scenario) -> tuple[list[float], list[tuple[float, str, dict[str, float]]]]:
        det = Detector(model, DetectorSettings(hold=False, outputs=False))
        zs, events = [], []
        for real, twin in pairs(scenario):
            step = det.step(real, twin)
            if step.response_z is not None:
                zs.append(step.response_z)
            if step.anomaly is not None:
                events.append((step.anomaly.onset_t, step.anomaly.test, step.anomaly.contributions))
        return zs, events

    nominal, _ = fly(vehicle.with_(seed=313, duration=180.0))
    assert len(nominal) > 500 and max(nominal) < THRESHOLD
    # thruster 1 stops 2 s into the 1350 µs turn (it runs from 28 to 36 s of every 36 s)
    zs, events = fly(vehicle.with_(seed=314, duration=45.0, faults=("thruster_failure:thruster=1",), fault_at=30.0))
    assert max(zs) > 2 * THRESHOLD  # the vehicle 13% slower than its twin, against a spread under 1%
    raised = [e for e in events if e[0] >= 30.0]
    assert raised
    onset, test, shares = raised[0]
    assert onset <= 32.0 and test == "residual" and shares == {"yaw_rate": 1.0}


def test_a_twin_re_anchor_holds_it_off_for_a_second() -> None:
    """The twin takes the vehicle's reported state when it re-anchors, and its climb comes back from it over about
    half a second: on development vehicles every throttle shortfall over 4.5 came 0.1-0.5 s after one."""
    rng = np.random.default_rng(4)
    test = ResponseTest({"yaw": ResponseStats(gain=GAIN, sigma=0.004)}, CH)
    assert [test.update(*_turn(i * DT, rng), 0.0) for i in range(30)][-1] is not None
    test.reanchored(3.0)
    after = [test.update(*_turn(3.0 + i * DT, rng, answer=0.5), 0.0) for i in range(1, 15)]
    assert after[:9] == [None] * 9 and after[-1] is not None and after[-1].z > THRESHOLD
