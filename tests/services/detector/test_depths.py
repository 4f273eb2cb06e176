"""The depths test: two water-pressure sensors parting, armed only once both follow the depth."""

import numpy as np
import pytest

from aura.common.schemas import Telemetry
from aura.services.detector.config import DetectorSettings
from aura.services.detector.depths import RHO_G, DepthsTest, departures
from aura.services.detector.detector import Detector

from .conftest import telemetry

DT = 0.1
ATMOSPHERE = 101325.0
THRESHOLD = DetectorSettings().depths_threshold
# ArduSub SITL's sensors: the first (the autopilot's) about 1 hPa of noise, the second 11.7 hPa a sample.
NOISE = (100.0, 1170.0)


def _sample(t: float, depth: float, rng: np.random.Generator, *, drift: float = 0.0, enclosure: bool = False,
            second: bool = True) -> Telemetry:
    """A vehicle at `depth` as ArduSub reports it. `drift` (m): the first sensor reads this much shallower, and the
    depth hold holds its reading, so the vehicle (and the second sensor) is that much deeper. `enclosure`: the first
    barometer is the enclosure's, as on a BlueROV2."""
    true = depth + drift
    first = 100500.0 if enclosure else ATMOSPHERE + RHO_G * depth
    values = {"depth": depth, "pressure": first + rng.normal(0.0, NOISE[0])}
    if second:
        values["pressure2"] = ATMOSPHERE + RHO_G * true + rng.normal(0.0, NOISE[1])
    return telemetry(t, values)


def _dive(test: DepthsTest, rng: np.random.Generator, **kwargs: bool) -> list[float]:
    """Down to 4.7 m in 15 s, then 55 s of hover (a metre's descent and climb at 16-26 s): every z reckoned."""
    zs = []
    for i in range(700):
        t = i * DT
        wave = 0.5 * (1 - np.cos(2 * np.pi * (t - 16.0) / 10.0)) if 16.0 <= t <= 26.0 else 0.0
        depth = min(4.7, 0.05 + 0.31 * t) + wave
        apart = test.update(_sample(t, depth, rng, **kwargs))
        if apart is not None:
            zs.append(apart.z)
    return zs


def test_two_water_sensors_arm_the_test_which_stays_below_over_the_dive_and_crosses_on_a_drift() -> None:
    test, rng = DepthsTest(), np.random.default_rng(3)
    zs = _dive(test, rng)
    assert test.water is not None
    first, second, span = test.water
    assert first == pytest.approx(RHO_G, rel=0.05) and second == pytest.approx(RHO_G, rel=0.05) and span >= 1.0
    assert len(zs) > 300 and max(abs(z) for z in zs) < THRESHOLD  # a climb and a descent move both alike
    # the first sensor drifts shallower at 0.05 m/s: ArduSub holds its reading, the second sees the vehicle sink
    crossed = None
    for i in range(100):
        apart = test.update(_sample(70.0 + i * DT, 4.7, rng, drift=0.05 * i * DT))
        if apart is not None and abs(apart.z) > THRESHOLD:
            crossed = i * DT, apart
            break
    assert crossed is not None
    after, apart = crossed
    assert 2.0 <= after <= 6.0  # the second sensor's noise bounds it: no test reaches 1 s at this margin
    assert apart.z < 0.0 and apart.second_now > apart.second_before  # the first minus the second fell
    assert apart.depth_now == pytest.approx(apart.depth_before, abs=0.01)
    shares = departures(apart)
    assert shares["pressure2"] > 0.9  # the sensor the reported depth does not follow


@pytest.mark.parametrize("layout", ["enclosure", "one sensor"])
def test_an_enclosure_barometer_or_a_single_sensor_keeps_the_test_silent_whatever_the_depth_sensor_does(
        layout: str) -> None:
    test, rng = DepthsTest(), np.random.default_rng(4)
    kwargs = {"enclosure": True} if layout == "enclosure" else {"second": False}
    assert _dive(test, rng, **kwargs) == []
    assert test.water is None
    for i in range(200):  # a drift of a metre in 20 s, the second sensor (if any) reading it
        assert test.update(_sample(70.0 + i * DT, 4.7, rng, drift=0.05 * i * DT, **kwargs)) is None


def test_a_vehicle_that_never_left_the_surface_layer_is_not_judged() -> None:
    test, rng = DepthsTest(), np.random.default_rng(5)
    for i in range(600):  # 60 s between 0.5 and 1.2 m: too little depth to tell a water sensor's slope
        assert test.update(_sample(i * DT, 0.85 + 0.35 * np.sin(i * DT / 5.0), rng)) is None
    assert test.water is None


def test_the_surface_starts_the_window_afresh_and_a_restart_forgets_the_judgment() -> None:
    test, rng = DepthsTest(), np.random.default_rng(6)
    _dive(test, rng)
    assert test.water is not None
    assert test.update(_sample(70.0, 0.1, rng)) is None  # at the surface
    assert all(test.update(_sample(70.1 + i * DT, 4.7, rng)) is None for i in range(100))  # a baseline again
    test.restart()
    assert test.water is None


def _pair(t: float, depth: float, rng: np.random.Generator, drift: float = 0.0) -> tuple[Telemetry, Telemetry]:
    real = _sample(t, depth, rng, drift=drift)
    twin = telemetry(t, {"depth": depth}, source="twin")
    return real, twin


@pytest.mark.parametrize("enabled", [True, False])
def test_the_detector_raises_a_depths_event_that_says_what_parted(model, enabled: bool) -> None:
    det = Detector(model, DetectorSettings(depths=enabled))
    rng = np.random.default_rng(9)
    events = []
    for i in range(800):
        t = i * DT
        depth = min(4.7, 0.05 + 0.31 * t)
        step = det.step(*_pair(t, depth, rng, drift=max(0.0, 0.05 * (t - 60.0))))
        if step.anomaly is not None:
            events.append(step.anomaly)
    if not enabled:
        assert events == [] and det.depths is None
        return
    assert len(events) == 1
    event = events[0]
    assert event.test == "depths" and event.dof == 1
    assert event.md2 > event.threshold == pytest.approx(THRESHOLD**2)
    assert event.onset_t >= 60.0 and event.detected_t <= 66.0
    assert event.depths is not None and event.depths.z < -THRESHOLD
    assert max(event.contributions, key=event.contributions.__getitem__) == "pressure2"
    assert set(event.contributions) <= {"pressure", "pressure2"}  # no residual channel of the model


def test_aura_s_simulated_bluerov2_has_an_enclosure_barometer_and_the_test_stays_silent_over_its_dives() -> None:
    """The simulator's MAVLink, as `aura telemetry` assembles it: SCALED_PRESSURE is the enclosure's (1005 hPa at
    any depth), SCALED_PRESSURE2 the depth sensor. Both reach the samples; the test never arms."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    from aura.services.telemetry.assembler import Assembler
    from aura.sim.simulation import Simulation
    from aura.sim.vehicle_link import VehicleLink

    link = VehicleLink(Simulation("bluerov2", pilot="descend", seed=3))
    parser, assembler, test = mavlink.MAVLink(None), Assembler(), DepthsTest()
    depths, seen = [], set()
    for _ in range(round(100.0 / link.sim.dt)):  # two descents of 15 s and two climbs
        for msg in link.step():
            assembler.feed(parser.parse_char(link.encode(msg)), link.sim.t)
        for real in assembler.samples():
            seen |= set(real.values)
            assert test.update(real) is None
            if (depth := real.get("depth")) is not None:
                depths.append(depth)
    assert {"pressure", "pressure2"} <= seen
    assert max(depths) - min(depths) > 2.0  # the dive spanned enough depth to judge
    judged = test.judged()
    assert judged is not None
    first, second, span = judged
    assert abs(first) < 0.05 * RHO_G and second == pytest.approx(RHO_G, rel=0.25) and span > 2.0
    assert test.water is None


def test_a_restarted_detector_keeps_the_judgment_and_does_not_need_a_dive_again(tmp_path, model) -> None:
    det, rng = Detector(model), np.random.default_rng(10)
    for i in range(300):  # the dive: armed once both sensors followed it
        det.step(*_pair(i * DT, min(4.7, 0.05 + 0.31 * i * DT), rng))
    assert det.depths is not None and det.depths.water is not None
    path = tmp_path / "detector.json"
    det.save_state(path)
    again = Detector(model)
    assert again.load_state(path)
    assert again.depths is not None and again.depths.water == pytest.approx(det.depths.water)
    # at a held depth, the drift is still found: no metre of depth needed first
    events = []
    for i in range(700):
        t = 30.0 + i * DT
        step = again.step(*_pair(t, 4.7, rng, drift=max(0.0, 0.05 * (t - 70.0))))
        if step.anomaly is not None:
            events.append(step.anomaly)
    assert [e.test for e in events] == ["depths"] and events[0].detected_t <= 76.0
    fresh = Detector(model)  # without the state, the test stays silent at a held depth
    assert all(fresh.step(*_pair(30.0 + i * DT, 4.7, rng)).depths_md2 is None for i in range(400))
