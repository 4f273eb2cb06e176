"""The reported heading against the gyro's yaw rate (aura.reasoning.gyro)."""

import itertools
import math

import msgspec
import pytest

from aura import reasoning
from aura.common.schemas import Anomaly, Reading, Telemetry
from aura.common.taxonomy import load_taxonomy
from aura.lab.fakes.samples import build
from aura.reasoning.gyro import heading_apart, heading_off_gyro

DT = 0.1


def _sample(t: float, yaw: float, rate: float, **attitude: float) -> Telemetry:
    values = {"yaw": yaw, "yaw_rate": rate, **attitude}
    return Telemetry(t=t, values={k: Reading(value=v, msg="ATTITUDE", field=k, unit="") for k, v in values.items()})


def _window(yaws: list[float], rates: list[float]) -> Anomaly:
    base = build([("vn", 0.4, 0.25, 1.0)])
    real = [_sample(base.onset_t - 2.0 + DT * i, y, r) for i, (y, r) in enumerate(zip(yaws, rates, strict=True))]
    return msgspec.structs.replace(base, window_real=real)


def test_a_heading_that_turns_with_the_gyro_says_nothing() -> None:
    rates = [0.0] * 10 + [0.3] * 20  # a turn starting, the heading integrating it
    yaws = [sum(0.5 * (a + b) * DT for a, b in itertools.pairwise(rates[:i + 1])) for i in range(30)]
    anomaly = _window(yaws, rates)
    assert heading_apart(anomaly) == pytest.approx(0.0, abs=1e-9)
    assert heading_off_gyro(anomaly) == 0.0


def test_a_heading_that_wraps_past_pi_with_the_gyro_says_nothing() -> None:
    yaws = [math.remainder(3.0 + 0.05 * i, math.tau) for i in range(30)]  # 0.5 rad/s across +-pi
    assert heading_off_gyro(_window(yaws, [0.5] * 30)) == 0.0


def test_a_compass_step_with_no_rate_and_a_turn_the_heading_does_not_show_both_count() -> None:
    stepped = _window([0.0] * 15 + [0.3] * 15, [0.0] * 30)  # a bias steps in: the heading jumps, nothing turns
    held = _window([0.0] * 30, [0.0] * 10 + [0.1] * 20)  # the gyro turns 0.19 rad, the estimate follows the compass
    assert heading_off_gyro(stepped) == 1.0
    assert heading_off_gyro(held) == 1.0
    assert heading_apart(held) == pytest.approx(-0.195, abs=1e-6)
    # below what integrating a 10 Hz window misses, it stays silent
    assert heading_off_gyro(_window([0.0] * 15 + [0.04] * 15, [0.0] * 30)) == 0.0


def test_a_rolled_vehicle_turns_its_heading_by_its_pitch_rate_too() -> None:
    """Rolled 40 degrees, a body pitch rate of 0.2 rad/s turns the heading by 0.2 sin(40 deg) a second."""
    base = build([("vn", 0.4, 0.25, 1.0)])
    roll, q = math.radians(40.0), 0.2
    real = [_sample(base.onset_t - 2.0 + DT * i, q * math.sin(roll) * DT * i, 0.0, roll=roll, pitch=0.0, pitch_rate=q)
            for i in range(30)]
    assert heading_off_gyro(msgspec.structs.replace(base, window_real=real)) == 0.0
    bare = [_sample(tm.t, tm.values["yaw"].value, 0.0) for tm in real]  # without the attitude: the yaw rate alone
    assert heading_off_gyro(msgspec.structs.replace(base, window_real=bare)) == 1.0


def test_without_both_readings_the_cue_is_silent() -> None:
    assert heading_apart(build([("vn", 0.4, 0.25, 1.0)])) is None
    assert reasoning.cues(build([("vn", 0.4, 0.25, 1.0)]))["heading_off_gyro"] == 0.0


def test_a_heading_apart_from_the_gyro_points_at_the_compass() -> None:
    taxonomy = load_taxonomy()
    anomaly = _window([0.0] * 30, [0.0] * 10 + [0.1] * 20)
    plain = msgspec.structs.replace(anomaly, window_real=[])

    def score(a: Anomaly) -> float:
        return next(s.score for s in reasoning.rank(a, taxonomy) if s.label == "magnetic_interference")

    assert score(anomaly) > score(plain) + 5.0
    assert "heading_off_gyro" in reasoning.WINDOW_CUES  # memory keeps no window: a stored case cannot show it
