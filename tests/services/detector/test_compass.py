"""The compass test: the strength of the field the compass reads stepping under held sticks."""

import math

import numpy as np
import pytest

from aura.common.channels import FIELD_CHANNELS, PILOT_CHANNELS
from aura.common.schemas import Telemetry
from aura.services.detector.compass import CompassSettings, CompassTest
from aura.services.detector.config import DetectorSettings
from aura.services.detector.detector import Detector

from .conftest import telemetry

DT = 0.1
THRESHOLD = DetectorSettings().compass_threshold
EARTH = 4.61e-5  # T: ArduSub SITL's 461 mG
NOISE = 3e-8  # T per axis: SITL's 0.3 mG


def _sample(t: float, rng: np.random.Generator, *, extra: tuple[float, float, float] = (0.0, 0.0, 0.0),
            turn_rate: float = 0.3, field: bool = True) -> Telemetry:
    """A vehicle turning at `turn_rate` (rad/s) under held sticks: the Earth's field (dipping 64 degrees) turns in
    its frame; `extra` (T, the vehicle's frame) is a field of steel or a magnet nearby."""
    yaw = turn_rate * t
    horizontal, down = EARTH * math.cos(math.radians(64.0)), EARTH * math.sin(math.radians(64.0))
    axes = (horizontal * math.cos(yaw), -horizontal * math.sin(yaw), down)
    values = {name: a + e + rng.normal(0.0, NOISE) for name, a, e in zip(FIELD_CHANNELS, axes, extra, strict=True)}
    sticks = {name: 1650.0 if name == "pilot_yaw" else 1500.0 for name in PILOT_CHANNELS}
    return telemetry(t, {"depth": 5.0, **sticks, **(values if field else {})}, mode="STABILIZE")


def _zs(test: CompassTest, n: int, rng: np.random.Generator, *, t0: float = 0.0, held_since: float | None = 0.0,
        **kwargs: object) -> list[float | None]:
    out = []
    for i in range(n):
        step = test.update(_sample(t0 + i * DT, rng, **kwargs), held_since)  # type: ignore[arg-type]
        out.append(None if step is None else step.z)
    return out


def test_a_turning_vehicle_stays_below_and_a_field_nearby_crosses_within_half_a_second() -> None:
    test, rng = CompassTest(), np.random.default_rng(1)
    zs = [z for z in _zs(test, 600, rng) if z is not None]
    assert len(zs) > 500 and max(abs(z) for z in zs) < THRESHOLD / 2  # a full turn every 21 s: |B| holds
    # 150 mG along the vehicle's x axis, as SITL's disturbance in F5
    crossed = None
    for i in range(10):
        step = test.update(_sample(60.0 + i * DT, rng, extra=(1.5e-5, 0.0, 0.0)), 0.0)
        if step is not None and abs(step.z) > THRESHOLD:
            crossed = i * DT, step
            break
    assert crossed is not None
    after, step = crossed
    assert after <= 0.5
    assert step.before == pytest.approx(EARTH, rel=0.001) and abs(step.now - step.before) > 1e-6
    assert step.spread == max(NOISE, CompassSettings().floor_t)  # a quiet compass: the floor


def test_a_step_smaller_than_the_least_that_counts_stays_below_however_quiet_the_compass() -> None:
    quiet = CompassSettings(floor_t=1e-9)
    test, rng = CompassTest(quiet), np.random.default_rng(2)
    _zs(test, 60, rng)
    small = [z for z in _zs(test, 10, rng, t0=6.0, extra=(0.0, 0.0, 0.5e-6)) if z is not None]  # 5 mG
    assert small and max(abs(z) for z in small) < THRESHOLD  # far above the noise, below the 15 mG that counts
    test.reset()
    _zs(test, 60, rng, t0=10.0)
    large = [z for z in _zs(test, 10, rng, t0=16.0, extra=(0.0, 0.0, 2.5e-6)) if z is not None]  # 25 mG
    assert max(abs(z) for z in large) > THRESHOLD


def test_sticks_that_moved_within_the_span_or_no_compass_keep_the_test_silent() -> None:
    test, rng = CompassTest(), np.random.default_rng(3)
    assert _zs(test, 100, rng, held_since=None) == [None] * 100
    # sticks held since 4 s: the baseline may not start before them
    recent = _zs(test, 20, rng, t0=10.0, held_since=10.0 + 4.0, extra=(1.5e-5, 0.0, 0.0))
    assert all(z is None for z in recent)
    test.reset()
    assert _zs(test, 100, rng, field=False) == [None] * 100  # an autopilot that sends no RAW_IMU


@pytest.mark.parametrize("enabled", [True, False])
def test_the_detector_raises_a_compass_event_that_says_how_the_field_stepped(model, enabled: bool) -> None:
    det = Detector(model, DetectorSettings(compass=enabled))
    rng = np.random.default_rng(4)
    events = []
    for i in range(400):
        t = i * DT
        real = _sample(t, rng, extra=(1.5e-5, 0.0, 0.0) if t >= 30.0 else (0.0, 0.0, 0.0))
        twin = telemetry(t, {name: r.value for name, r in real.values.items()}, source="twin")
        step = det.step(real, twin)
        if step.anomaly is not None:
            events.append(step.anomaly)
    if not enabled:
        assert events == [] and det.compass is None
        return
    assert len(events) == 1
    event = events[0]
    assert event.test == "compass" and event.dof == 1
    assert event.md2 > event.threshold == pytest.approx(THRESHOLD**2)
    assert event.onset_t >= 30.0 and event.detected_t <= 30.6
    assert event.field is not None and abs(event.field.z) > THRESHOLD
    assert abs(event.field.now - event.field.before) > 1e-6
    assert set(event.contributions) == set(FIELD_CHANNELS)


def test_aura_s_simulated_compass_reaches_the_samples_and_holds_its_strength_through_turns() -> None:
    """The simulator's RAW_IMU, as `aura telemetry` assembles it: the Earth's field turned by the attitude, so the
    test judges the held turns and stays below."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    from aura.services.telemetry.assembler import Assembler
    from aura.sim.simulation import Simulation
    from aura.sim.vehicle_link import VehicleLink

    link = VehicleLink(Simulation("bluerov2", pilot="yaw", seed=3))
    gcs = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    ask = mavlink.MAVLink_request_data_stream_message(1, 1, mavlink.MAV_DATA_STREAM_ALL, 10, 1)
    link.handle(mavlink.MAVLink(None).parse_char(ask.pack(gcs)))
    parser, assembler, test = mavlink.MAVLink(None), Assembler(), CompassTest()
    zs, strengths, yaws = [], [], []
    for _ in range(round(72.0 / link.sim.dt)):  # two turns each way
        for msg in link.step():
            assembler.feed(parser.parse_char(link.encode(msg)), link.sim.t)
        for real in assembler.samples():
            values = [real.get(name) for name in FIELD_CHANNELS]
            if None in values:
                continue
            strengths.append(math.sqrt(sum(v * v for v in values)))  # type: ignore[operator]
            yaws.append(real.get("yaw"))
            step = test.update(real, 0.0)
            if step is not None:
                zs.append(step.z)
    assert max(yaws) - min(yaws) > 3.0  # type: ignore[operator]
    assert len(strengths) > 500 and max(strengths) - min(strengths) < 1.5e-6
    assert np.mean(strengths) == pytest.approx(EARTH, rel=0.01)
    assert len(zs) > 50 and max(abs(z) for z in zs) < THRESHOLD
