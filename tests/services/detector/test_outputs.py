"""The outputs test: the autopilot's thruster outputs stepping from where they settled under a held mode and sticks."""

import numpy as np
import pytest

from aura.common.channels import CHANNELS, PILOT_CHANNELS
from aura.common.schemas import Reading, Telemetry
from aura.services.detector.config import DetectorSettings
from aura.services.detector.detector import Detector
from aura.services.detector.outputs import OutputsSettings, OutputsTest

from .conftest import telemetry

DT = 0.1
SETTINGS = OutputsSettings()
THRESHOLD_MD2 = DetectorSettings().outputs_threshold ** 2


def _outputs(t: float, rng: np.random.Generator, *, lost: float = 0.0, heavier: float = 0.0,
             mode: str = "ALT_HOLD", throttle_us: float = 1500.0, wander: float = 8.0) -> Telemetry:
    """An ALT_HOLD hover as ArduSub holds it: the depth controller's common-mode wander on both vertical outputs, the
    roll controller's 1 µs on their difference. `lost`: the answer to a dead vertical thruster (servo5 up, the
    difference); `heavier`: to a buoyancy loss (both down)."""
    common = 1530.0 + wander * np.sin(2 * np.pi * t / 3.1) + rng.normal(0.0, 2.0) - heavier
    roll = rng.normal(0.0, 0.7)
    values = {f"servo{n}": 1500.0 + round(rng.normal(0.0, 0.4)) for n in range(1, 5)}
    values.update(servo5=round(common + roll + lost), servo6=round(common - roll))
    sticks = {name: throttle_us if name == "pilot_throttle" else 1500.0 for name in PILOT_CHANNELS}
    return telemetry(t, values | sticks, mode=mode)


def _fly(test: OutputsTest, n: int, *, t0: float = 0.0, seed: int = 1, **kwargs: float) -> list[float | None]:
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        step = test.update(_outputs(t0 + i * DT, rng, **kwargs))  # type: ignore[arg-type]
        out.append(None if step is None else step.md2)
    return out


def test_a_settled_hover_stays_below_and_a_dead_vertical_thruster_crosses_within_half_a_second() -> None:
    test = OutputsTest("vectored")
    hover = _fly(test, 900)  # a minute and a half of hover, the depth controller wandering by 8 µs
    first = next(i for i, m in enumerate(hover) if m is not None)
    # not before settle + baseline + gap + short (11.8 s)
    assert first * DT == pytest.approx(SETTINGS.settle_s + SETTINGS.baseline_s + SETTINGS.gap_s + SETTINGS.short_s,
                                       abs=0.15)
    md2 = [m for m in hover if m is not None]
    assert len(md2) > 700 and max(md2) < THRESHOLD_MD2
    # the autopilot's answer to a dead servo5 thruster: +25 µs on it, which the common-mode wander (8 µs) dwarfs on
    # each output alone, but which the outputs' difference never makes of itself
    rng = np.random.default_rng(2)
    steps = [test.update(_outputs(90.0 + i * DT, rng, lost=25.0)) for i in range(8)]  # type: ignore[arg-type]
    crossed = [i for i, s in enumerate(steps) if s is not None and s.md2 > THRESHOLD_MD2]
    assert crossed and crossed[0] * DT <= 0.5
    step = steps[crossed[0]]
    assert step is not None
    shares = step.contributions()
    assert max(shares, key=shares.__getitem__) == "servo5" and sum(shares.values()) == pytest.approx(1.0)
    assert step.now["servo5"] - step.before["servo5"] > 10.0
    assert step.spread["servo5"] > 3.0 and step.spread["servo1"] < 1.0


def test_a_common_step_larger_than_the_wander_crosses_too() -> None:
    test = OutputsTest("vectored")
    assert max(m for m in _fly(test, 300) if m is not None) < THRESHOLD_MD2
    heavier = _fly(test, 6, t0=30.0, seed=3, heavier=100.0)  # a buoyancy loss the depth controller holds
    assert any(m is not None and m > THRESHOLD_MD2 for m in heavier)


def test_a_stick_or_mode_change_starts_the_stretch_afresh_and_missing_outputs_reset_it() -> None:
    test = OutputsTest("vectored")
    assert _fly(test, 200)[-1] is not None
    # the pilot climbs a little: the outputs' answer to it is no fault, and the stretch starts again
    after_stick = _fly(test, 50, t0=20.0, throttle_us=1560.0, heavier=60.0)
    assert after_stick == [None] * 50
    # the same sticks within stick_us are the same stretch
    test = OutputsTest("vectored")
    _fly(test, 200, throttle_us=1503.0)
    assert _fly(test, 5, t0=20.0, throttle_us=1500.0)[-1] is not None
    # a mode change: the stretch starts again
    assert _fly(test, 50, t0=20.5, mode="STABILIZE", heavier=60.0) == [None] * 50
    # a sample without its outputs forgets the stretch
    rng = np.random.default_rng(4)
    real = _outputs(26.0, rng, mode="STABILIZE")
    del real.values["servo3"]
    assert test.update(real) is None
    assert _fly(test, 50, t0=26.1, mode="STABILIZE") == [None] * 50


def test_outputs_that_do_not_move_read_zero() -> None:
    test = OutputsTest("vectored")
    steady = _fly(test, 200, wander=0.0)
    # MANUAL-like outputs, one fixed value each: the floor keeps the statistic finite
    rng = np.random.default_rng(0)
    for i in range(200):
        real = _outputs(40.0 + i * DT, rng, mode="MANUAL", wander=0.0)
        for n in range(1, 7):
            real.values[f"servo{n}"] = Reading(value=1600.0, msg="SERVO_OUTPUT_RAW", field=f"servo{n}_raw", unit="us")
        step = test.update(real)
    assert step is not None and step.md2 == 0.0 and step.contributions() == {}
    assert all(m is None or np.isfinite(m) for m in steady)


def test_an_unknown_frame_is_refused() -> None:
    with pytest.raises(ValueError, match="frame"):
        OutputsTest("octo")


@pytest.mark.parametrize("enabled", [True, False])
def test_the_detector_raises_an_outputs_event_the_twin_residual_does_not_see(model, enabled: bool) -> None:
    det = Detector(model, DetectorSettings(outputs=enabled))
    rng = np.random.default_rng(6)
    events = []
    for i in range(400):
        t = i * DT
        real = _outputs(t, rng, lost=30.0 if t >= 30.0 else 0.0)
        # a twin flying on those outputs agrees with the vehicle, which the autopilot holds where it was
        twin = telemetry(t, {name: r.value for name, r in real.values.items()}, source="twin")
        step = det.step(real, twin)
        if step.anomaly is not None:
            events.append(step.anomaly)
    if not enabled:
        assert events == []
        return
    assert len(events) == 1
    event = events[0]
    assert event.test == "outputs" and event.md2 > event.threshold == pytest.approx(THRESHOLD_MD2)
    assert event.dof == 6 and event.onset_t >= 30.0 and event.detected_t <= 30.8
    assert max(event.contributions, key=event.contributions.__getitem__) == "servo5"


def test_an_outputs_event_carries_the_velocities_that_stayed_and_the_outputs_that_moved(model) -> None:
    """A dead horizontal thruster in a held STABILIZE turn: ArduSub answers with a few µs on every horizontal output
    (SITL: 6 µs against 1.4 of wander) before the vehicle's speed shows it; the event says both."""
    from aura.reasoning import facts
    from aura.reasoning.signature import held_outputs

    det = Detector(model)
    rng = np.random.default_rng(8)
    events = []
    for i in range(400):
        t = i * DT
        real = _outputs(t, rng, mode="STABILIZE")
        for n, sign in zip(range(1, 5), (1, -1, -1, 1), strict=True):
            value = 1500.0 + 60.0 * sign + rng.normal(0.0, 1.0) + (6.0 * sign if t >= 30.0 else 0.0)
            real.values[f"servo{n}"] = Reading(value=round(value), msg="SERVO_OUTPUT_RAW", field=f"servo{n}_raw",
                                               unit="us")
        for name, value in (("vn", 0.3 + rng.normal(0.0, 0.005)), ("ve", rng.normal(0.0, 0.005)), ("yaw", 0.0)):
            ch = CHANNELS[name]
            real.values[name] = Reading(value=value, msg=ch.mavlink_msg, field=ch.field, unit=ch.unit)
        twin = telemetry(t, {name: r.value for name, r in real.values.items()}, source="twin")
        step = det.step(real, twin)
        if step.anomaly is not None:
            events.append(step.anomaly)
    assert len(events) == 1
    event = events[0]
    assert event.test == "outputs" and event.detected_t <= 30.8
    held = event.held
    assert held is not None
    assert held.surge_now == pytest.approx(held.surge_before, abs=0.02)  # the speed has not changed yet
    assert held.outputs_now["servo1"] - held.outputs_before["servo1"] > 3.0
    assert held.outputs_now["servo2"] - held.outputs_before["servo2"] < -3.0
    assert set(held.outputs_spread) == {"servo1", "servo2", "servo3", "servo4"}
    assert held_outputs(held) > 0.9  # the rules read a turning moment the controller answered
    # and say it in words: the outputs stepped, the speed did not
    said = facts(event)[0]
    assert said.startswith("With the sticks unchanged, the thruster outputs stepped; the vehicle's speed: "
                           "surge from 0.30 to 0.30")
    assert "the horizontal thruster outputs moved meanwhile (servo1 +" in said
