"""The anomaly's battery-current entry: the current since onset against what the outputs ask by the T200 table."""

import numpy as np
import pytest

from aura.common.schemas import Telemetry
from aura.common.thruster import draw
from aura.services.detector.anomaly import draw_entry

from .conftest import telemetry

ONSET = 10.0
TRANSIT = (1300.0, 1300.0, 1700.0, 1700.0, 1500.0, 1500.0)
VOLTAGE = 15.6
ELECTRONICS = 0.45  # A, unknown to the table: the entry must take it from before onset


Pairs = list[tuple[Telemetry, Telemetry]]


def _window(*, dead: int | None, spike_at: float | None = None, start: float = 5.0, end: float = 10.4,
            current_age: float = 0.0, gain: float = 1.0, hover_before: bool = False) -> Pairs:
    """A transit at 10 Hz (a hover before onset with `hover_before`), read by a sensor `gain` x the table's draw;
    from onset on thruster `dead` draws nothing (its output still commanded)."""
    rng = np.random.default_rng(4)
    window = []
    for t in np.arange(start, end, 0.1):
        outputs = [1500.0] * 6 if hover_before and t < ONSET else list(TRANSIT)
        current = ELECTRONICS + gain * draw(outputs, VOLTAGE) + rng.normal(0.0, 0.05)
        if dead is not None and t >= ONSET:
            current -= draw([outputs[dead - 1]], VOLTAGE)
        if spike_at is not None and abs(t - spike_at) < 0.05:
            outputs[0] = 1100.0  # an output read out of step with the current
        values = {"battery_current": current, "battery_voltage": VOLTAGE,
                  **{f"servo{n}": pwm for n, pwm in enumerate(outputs, 1)}}
        ages = {"battery_current": current_age} if t >= ONSET else {}
        window.append((telemetry(float(t), values, ages=ages), telemetry(float(t), {}, source="twin")))
    return window


def _missing(entry: object) -> float:
    assert entry is not None
    return (entry.expected - entry.observed) / 100.0  # type: ignore[attr-defined]


def test_a_dead_thruster_shows_as_its_own_draw_missing_and_a_sound_vehicle_as_none() -> None:
    one = draw([TRANSIT[0]], VOLTAGE)
    dead = draw_entry(_window(dead=1), ONSET, "vectored")
    assert dead is not None
    assert (dead.channel, dead.mavlink_msg, dead.field, dead.unit) == (
        "battery_current", "SYS_STATUS", "current_battery", "cA")
    assert _missing(dead) == pytest.approx(one, abs=0.1)
    assert dead.deviation == pytest.approx(dead.observed - dead.expected)
    assert abs(_missing(draw_entry(_window(dead=None), ONSET, "vectored"))) < 0.1


def test_a_sensor_reading_a_tenth_high_is_no_missing_draw_when_the_outputs_change_at_onset() -> None:
    # hover before onset, transit after: the table's draw rises by 18 A, the reading by 19.8 A
    assert abs(_missing(draw_entry(_window(dead=None, gain=1.1, hover_before=True), ONSET, "vectored"))) < 0.1
    # while a dead thruster still shows, less what the sensor's error could explain
    one = draw([TRANSIT[0]], VOLTAGE)
    assert _missing(draw_entry(_window(dead=1, gain=1.0, hover_before=True), ONSET, "vectored")) > one - 2.0


def test_an_output_read_out_of_step_is_not_a_missing_draw() -> None:
    spiked = draw_entry(_window(dead=None, spike_at=10.1), ONSET, "vectored")
    assert abs(_missing(spiked)) < 0.1  # the table says 20 A more at that sample
    # A current read long before the outputs (SYS_STATUS at 1 Hz in a ground station's log) says nothing.
    assert draw_entry(_window(dead=1, current_age=0.6), ONSET, "vectored") is None


@pytest.mark.parametrize(("start", "end", "frame"), [(9.5, 10.4, "vectored"), (5.0, 9.9, "vectored"),
                                                     (5.0, 10.4, None), (5.0, 10.4, "quad")])
def test_no_entry_without_a_baseline_readings_since_onset_or_a_known_frame(start: float, end: float,
                                                                          frame: str | None) -> None:
    assert draw_entry(_window(dead=1, start=start, end=end), ONSET, frame) is None


@pytest.mark.slow
@pytest.mark.parametrize(("fault", "lost"), [("thruster_failure:thruster=2", True),
                                             ("tether_snag:force=40,azimuth=90", False)])
def test_a_simulated_dead_thruster_lacks_its_draw_and_a_sideways_pull_does_not(fault: str, lost: bool) -> None:
    """Through the MAVLink link, the telemetry service and the detector: the entry and the rules' reading."""
    from aura.pipeline import Scenario, pairs
    from aura.reasoning import cues
    from aura.services.detector.detector import Detector
    from aura.services.detector.model import default_model

    detector = Detector(default_model("vectored"))
    scenario = Scenario(pilot="transit", faults=(fault,), fault_at=30.0, seed=211, duration=34.0)
    anomaly = next(a for real, twin in pairs(scenario)
                   if (a := detector.step(real, twin).anomaly) is not None and a.onset_t >= 29.0)
    entry = next(e for e in anomaly.signature if e.channel == "battery_current")
    read = cues(anomaly)
    if lost:
        assert _missing(entry) > 2.0 and read["draw_lost"] > 0.9
    else:
        assert abs(_missing(entry)) < 0.3 and read["draw_lost"] == 0.0


def test_a_sensor_read_at_its_learnt_scale_shows_a_dead_thruster_as_one() -> None:
    one = draw([TRANSIT[0]], VOLTAGE)
    window = _window(dead=None, gain=2.7)
    for real, _ in window:
        if real.t >= ONSET:
            real.values["battery_current"].value -= 2.7 * one  # the sensor reads the lost draw at its scale too
    dead = draw_entry(window, ONSET, "vectored", current_scale=2.7)
    assert _missing(dead) == pytest.approx(one, abs=0.25)  # in the table's units, one thruster's draw
    assert _missing(draw_entry(window, ONSET, "vectored")) > 2.0 * one  # read as it is: more than one draws


def test_outputs_a_servo_driven_twin_does_not_predict_are_expected_at_their_level_before_onset() -> None:
    from aura.services.detector.anomaly import _before, signature

    window = _window(dead=None)
    for real, _ in window:
        if real.t >= ONSET:
            real.values["servo5"].value = 1580.0  # the autopilot compensating
    base = _before(window, ONSET, "vectored")
    assert base["servo5"] == 1500.0
    real, twin = window[-1]
    entries = {e.channel: e for e in signature(real, twin, {}, 0.05, baseline=base)}
    assert (entries["servo5"].expected, entries["servo5"].observed) == (1500.0, 1580.0)
    assert "servo5" not in {e.channel for e in signature(real, twin, {}, 0.05)}
