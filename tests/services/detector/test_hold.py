"""The hold test: a change of the vehicle's own settled velocity under unchanged sticks."""

import math

import numpy as np
import pytest

from aura.common.channels import CHANNELS, PILOT_CHANNELS
from aura.common.schemas import HeldVelocity, Reading
from aura.common.taxonomy import load_taxonomy
from aura.reasoning import cues
from aura.services.detector.config import DetectorSettings
from aura.services.detector.detector import Detector, chi2_threshold
from aura.services.detector.hold import HoldSettings, HoldTest

from .conftest import telemetry

DT = 0.1
YAW = 1.0
THRESHOLD = chi2_threshold(1e-8, 2)


def _sample(t: float, surge: float, sway: float = 0.0, *, forward_us: float = 1700.0, noise: float = 0.0,
            rng: np.random.Generator | None = None, yaw: float = YAW) -> object:
    u = surge + (rng.normal(0.0, noise) if rng is not None else 0.0)
    v = sway + (rng.normal(0.0, noise) if rng is not None else 0.0)
    c, s = math.cos(yaw), math.sin(yaw)
    real = telemetry(t, {"vn": c * u - s * v, "ve": s * u + c * v, "yaw": yaw})
    for name in PILOT_CHANNELS:
        value = forward_us if name == "pilot_forward" else 1500.0
        real.values[name] = Reading(value=value, msg="RC_CHANNELS", field=CHANNELS[name].field, unit="us")
    return real


def _fly(test: HoldTest, speeds: list[float], *, t0: float = 0.0, held_since: float = 0.0, noise: float = 0.02,
         seed: int = 3) -> list[object]:
    rng = np.random.default_rng(seed)
    return [test.update(_sample(t0 + i * DT, u, noise=noise, rng=rng), held_since)  # type: ignore[arg-type]
            for i, u in enumerate(speeds)]


def test_a_steady_hold_stays_below_the_threshold_and_a_slowdown_crosses_it() -> None:
    test = HoldTest(HoldSettings(sigma=0.018))
    steady = _fly(test, [0.7] * 600)  # a minute of transit at one speed, 2 cm/s of sensor noise
    assert steady[:50] == [None] * 50  # not before settle + baseline + gap + short (5.5 s)
    md2 = [c.md2 for c in steady if c is not None]  # type: ignore[attr-defined]
    assert len(md2) > 400 and max(md2) < THRESHOLD
    slowed = _fly(test, [0.6] * 20, t0=60.0, seed=4)  # the same sticks, 0.1 m/s slower (line on the frame)
    crossed = [i for i, c in enumerate(slowed) if c is not None and c.md2 > THRESHOLD]  # type: ignore[attr-defined]
    assert crossed and crossed[0] * DT <= 1.0
    change = slowed[crossed[0] + 5]
    assert change.before[0] == pytest.approx(0.7, abs=0.02)  # type: ignore[attr-defined]
    assert change.now[0] < 0.67  # type: ignore[attr-defined]
    # the change is stated north/east at the vehicle's heading: straight back along it
    dn, de = change.change_ne  # type: ignore[attr-defined]
    assert math.atan2(-de, -dn) == pytest.approx(YAW, abs=0.3)
    assert change.contributions() == pytest.approx(  # type: ignore[attr-defined]
        {"vn": math.cos(YAW) ** 2, "ve": math.sin(YAW) ** 2}, abs=0.15)


def test_a_stick_change_a_reset_and_missing_input_start_the_stretch_afresh() -> None:
    test = HoldTest()
    assert _fly(test, [0.7] * 100)[-1] is not None
    # the sticks moved at t = 10 s: nothing until the new stretch has settled and filled its baseline
    after = _fly(test, [0.3] * 54, t0=10.0, held_since=10.0)
    assert after == [None] * 54
    assert _fly(test, [0.3] * 3, t0=15.5, held_since=10.0)[-1] is not None
    test.reset()  # a gate
    assert _fly(test, [0.3] * 50, t0=19.0, held_since=10.0) == [None] * 50
    unknown = test.update(_sample(30.0, 0.3), None)  # type: ignore[arg-type]
    assert unknown is None
    broken = _sample(30.1, 0.3)
    broken.values["vn"] = Reading(value=math.nan, msg="GLOBAL_POSITION_INT", field="vx", unit="cm/s")  # type: ignore[attr-defined]
    assert test.update(broken, 30.0) is None  # type: ignore[arg-type]


def _pair(t: float, surge: float, rng: np.random.Generator) -> tuple[object, object]:
    """The real vehicle at `surge`, and a twin that says the same: no residual, only the vehicle's own change."""
    real = _sample(t, surge, noise=0.01, rng=rng)
    twin = telemetry(t, {name: r.value for name, r in real.values.items() if name in ("vn", "ve", "yaw")},  # type: ignore[attr-defined]
                     source="twin")
    return real, twin


@pytest.mark.parametrize("hold", [True, False])
def test_the_detector_raises_a_hold_event_that_says_what_changed(model, hold: bool) -> None:
    det = Detector(model, DetectorSettings(hold=hold))
    rng = np.random.default_rng(5)
    events = []
    for i in range(400):
        t = i * DT
        surge = 0.7 if t < 30.0 else 0.55
        real, twin = _pair(t, surge, rng)
        step = det.step(real, twin)  # type: ignore[arg-type]
        if step.anomaly is not None:
            events.append(step.anomaly)
    if not hold:
        assert events == []  # the twin agrees with the vehicle throughout: the residual test sees nothing
        return
    assert len(events) == 1
    event = events[0]
    assert event.test == "hold" and event.dof == 2 and event.md2 > event.threshold
    assert event.onset_t >= 30.0 and event.detected_t <= 31.5
    assert set(event.contributions) == {"vn", "ve"}
    assert event.held is not None and event.held.surge_before == pytest.approx(0.7, abs=0.02)
    assert event.held.surge_now < 0.65
    assert cues(event)["slower"] > 0.9  # a slowdown straight along the way it was going

    # the agents read what changed: in the rules' text, and in the LLM's data
    import json

    from aura.services.agent_a.characterise import characterise, llm_input
    from aura.services.agent_a.config import AgentASettings

    text = characterise(event, [], None).text
    assert "With the sticks unchanged, the vehicle's own speed changed: surge from 0.70 to" in text
    data = json.loads(llm_input(event, [], AgentASettings(), load_taxonomy()).split("<data>", 1)[1]
                      .rsplit("</data>", 1)[0])
    assert data["anomaly"]["test"] == "hold" and data["anomaly"]["held"]["surge_before"] == pytest.approx(0.7, abs=0.02)


def test_slower_reads_the_direction_of_a_held_change(model, make_pair) -> None:
    real, twin = make_pair(0.0)
    det = Detector(model)
    base = det._raise(0.0, 0.0, real, twin, r=np.zeros(len(model.channels)), m2=1.0, th=2.0, dof=2)
    slowdown = HeldVelocity(surge_before=0.8, sway_before=0.0, surge_now=0.6, sway_now=0.01)
    pushed = HeldVelocity(surge_before=0.8, sway_before=0.0, surge_now=0.8, sway_now=0.25)
    standing = HeldVelocity(surge_before=0.02, sway_before=0.0, surge_now=0.2, sway_now=0.0)
    import msgspec

    speedup = HeldVelocity(surge_before=0.8, sway_before=0.0, surge_now=1.0, sway_now=0.01)
    assert cues(msgspec.structs.replace(base, held=slowdown))["slower"] > 0.95
    assert cues(msgspec.structs.replace(base, held=pushed))["slower"] == 0.0
    assert cues(msgspec.structs.replace(base, held=standing))["slower"] == 0.0  # no way it was going
    # faster along the way: a push from behind, which line on the frame or a weak thruster never gives
    assert cues(msgspec.structs.replace(base, held=speedup))["faster"] > 0.95
    assert cues(msgspec.structs.replace(base, held=slowdown))["faster"] == 0.0
    assert cues(msgspec.structs.replace(base, held=pushed))["faster"] == 0.0


def test_line_on_the_frame_in_a_transit_is_seen_by_the_hold_test_only() -> None:
    """A simulated vehicle, randomised away from the twin, catches line (1.8 x drag) in a held transit: the
    shipped model's residual covariance spans vehicles whose drag differs more than that, so only the hold test
    sees it, and it says the vehicle slowed along its way."""
    from aura.pipeline import Scenario, pairs
    from aura.services.detector.model import default_model

    scenario = Scenario(pilot="transit", faults=("entanglement_drag:factor=1.8",), fault_at=30.0, seed=204,
                        duration=36.0, link="model")
    model = default_model("vectored")
    found = {}
    for hold in (True, False):
        det = Detector(model, DetectorSettings(hold=hold))
        events = [a for real, twin in pairs(scenario) if (a := det.step(real, twin).anomaly) is not None]
        found[hold] = [a for a in events if a.onset_t >= 29.0]  # the descent from the surface is not the fault
    assert found[False] == []
    (event,) = found[True]
    assert event.test == "hold" and 30.0 <= event.onset_t <= event.detected_t <= 32.0
    assert cues(event)["slower"] > 0.8


def test_the_hold_test_keeps_the_horizontal_outputs_over_the_same_spans() -> None:
    test = HoldTest()
    rng = np.random.default_rng(8)
    changes = []
    spreads = []
    for i in range(120):
        t = i * DT
        real = _sample(t, 0.7 if t < 8.0 else 0.6, noise=0.01, rng=rng)
        step = 0.0 if t < 8.0 else 20.0  # the heading controller takes up a turning moment at t = 8 s
        for n, (out, sign) in enumerate(zip((1300.0, 1300.0, 1700.0, 1700.0), (-1, 1, 1, -1), strict=True), 1):
            real.values[f"servo{n}"] = Reading(value=out + sign * step, msg="SERVO_OUTPUT_RAW",  # type: ignore[attr-defined]
                                               field=f"servo{n}_raw", unit="us")
        changes.append((test.update(real, 0.0), test.outputs()))  # type: ignore[arg-type]
        spreads.append(test.spread())
    (early, (early_before, early_now)), (after, (before, now)) = changes[79], changes[92]
    assert early is not None and after is not None  # t = 7.9 s, before the change; 9.2 s, its baseline wholly before
    assert early_now == pytest.approx(early_before) and early_now["servo1"] == pytest.approx(1300.0)
    moved = {n: now[n] - before[n] for n in now}
    assert moved == pytest.approx({"servo1": -20.0, "servo2": 20.0, "servo3": 20.0, "servo4": -20.0})
    # the outputs held still over that baseline (the rules read the step against their wander); the last baseline
    # holds the step itself
    assert spreads[92] == pytest.approx(dict.fromkeys(("servo1", "servo2", "servo3", "servo4"), 0.0))
    assert min(spreads[-1].values()) > 5.0
    # a vehicle that does not report its outputs: the change is stated without them
    plain = HoldTest()
    assert _fly(plain, [0.7] * 80)[-1] is not None and plain.outputs() == ({}, {})


@pytest.mark.parametrize(("fault", "seed", "moved"), [
    ("thruster_degradation:thruster=1,efficiency=0.5", 7, True),
    ("thruster_degradation:thruster=3,efficiency=0.5", 8, True),
    ("water_current:speed=0.3,direction=90", 7, False),
    ("water_current:speed=0.3,direction=180", 9, False),
])
def test_a_weak_thruster_moves_the_held_outputs_and_a_current_does_not(fault: str, seed: int, moved: bool) -> None:
    """In a held transit both change the vehicle's speed; only a thruster makes the autopilot hold a heading
    against a new turning moment, which the hold event carries and the rules read."""
    from aura.pipeline import Scenario, pairs
    from aura.services.detector.model import default_model

    scenario = Scenario(pilot="transit", faults=(fault,), fault_at=30.0, seed=seed, duration=36.0, link="model")
    # the hold event's payload (the outputs test, which reads the same outputs, would raise the weak thruster first)
    det = Detector(default_model("vectored"), DetectorSettings(outputs=False))
    events = [a for real, twin in pairs(scenario)
              if (a := det.step(real, twin).anomaly) is not None and a.onset_t >= 29.0]
    assert events and events[0].test == "hold" and events[0].held is not None
    assert set(events[0].held.outputs_now) == {"servo1", "servo2", "servo3", "servo4"}
    assert (cues(events[0])["held_outputs"] > 0.9) if moved else (cues(events[0])["held_outputs"] == 0.0)
