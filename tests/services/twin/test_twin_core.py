"""The twin's logic without Zenoh: simulated real telemetry in, twin telemetry out."""

import logging
import math
from collections.abc import Iterator

import msgspec
import numpy as np
import pytest

from aura.common.channels import SERVO_CHANNELS, wrap_angle
from aura.common.config import ConfigError, load_section
from aura.common.schemas import Reading, Telemetry
from aura.common.vehicle import load_params
from aura.services.twin.config import TwinSettings
from aura.services.twin.core import STATE_CHANNELS, Twin
from aura.sim.link_model import FAST_RATES, LinkModel
from aura.sim.sensors import QUIET
from aura.sim.simulation import Simulation

BASE = load_params("bluerov2")
ANGLES = {"roll", "pitch", "yaw", "heading"}


def real_stream(seconds: float, *, params: object = BASE, faults: tuple[str, ...] = (), fault_at: float = 0.0,
                seed: int = 1, pilot: str = "mission", fast: bool = False, quiet: bool = False) -> Iterator[Telemetry]:
    sim = Simulation(params, pilot=pilot, faults=faults, fault_at=fault_at, seed=seed,  # type: ignore[arg-type]
                     noise=QUIET if quiet else None)
    link = LinkModel(frame="vectored", rates=FAST_RATES if fast else LinkModel(frame=None).rates,
                     publish_hz=50.0 if fast else 10.0)
    for sample in sim.run(seconds):
        tel = link(sample)
        if tel is not None:
            yield tel


def residuals(twin: Twin, stream: Iterator[Telemetry]) -> dict[str, list[float]]:
    out: dict[str, list[float]] = {}
    for real in stream:
        pred = twin.predict(real)
        if pred is None or pred.reanchored:
            continue
        for name, reading in pred.values.items():
            observed = real.get(name)
            if observed is None:
                continue
            d = reading.value - observed
            out.setdefault(name, []).append(wrap_angle(d) if name in ANGLES else d)
    return out


def rms(xs: list[float]) -> float:
    return math.sqrt(sum(x * x for x in xs) / len(xs))


def test_prediction_has_the_real_samples_time_vehicle_and_channels() -> None:
    twin = Twin(BASE, TwinSettings())
    for real in real_stream(3.0):
        pred = twin.predict(real)
        assert pred is not None
        assert (pred.t, pred.vehicle, pred.source, pred.frame) == (real.t, real.vehicle, "twin", "vectored")
        assert set(pred.values) == set(STATE_CHANNELS) | set(SERVO_CHANNELS[:6])
        assert pred.mode == real.mode and pred.armed == real.armed
        assert pred.values["depth"].msg == "GLOBAL_POSITION_INT" and pred.values["depth"].field == "relative_alt"
        assert pred.values["servo3"].unit == "us"


def test_a_twin_of_the_same_vehicle_tracks_it_closely() -> None:
    twin = Twin(BASE, TwinSettings(reanchor_period=0.0))  # no scheduled re-anchors: pure prediction
    res = residuals(twin, real_stream(60.0, fast=True, quiet=True))
    assert twin.stats["reanchor:scheduled"] == 0
    assert rms(res["depth"]) < 0.02
    assert rms(res["yaw"]) < math.radians(1.0)
    assert max(abs(x) for x in res["servo1"]) < 40.0
    assert rms(res["servo5"]) < 5.0


def test_servo_input_drives_the_thrusters_and_predicts_no_servos() -> None:
    twin = Twin(BASE, TwinSettings(input="servo", reanchor_period=5.0))
    res = residuals(twin, real_stream(30.0, fast=True, quiet=True))
    assert not any(name.startswith("servo") for name in res)
    assert rms(res["depth"]) < 0.05
    assert rms(res["yaw"]) < math.radians(2.0)


def test_scheduled_reanchors_come_at_the_period_and_mode_changes_add_events() -> None:
    twin = Twin(BASE, TwinSettings(reanchor_period=5.0))
    flags = [p.reanchored for r in real_stream(60.0, pilot="hover") if (p := twin.predict(r)) is not None]
    assert flags[0] is True
    assert twin.stats["reanchor:start"] == 1
    assert twin.stats["reanchor:scheduled"] == pytest.approx(60.0 / 5.0, abs=1)
    assert sum(flags) == twin.reanchors
    twin = Twin(BASE, TwinSettings(reanchor_period=30.0))
    list(map(twin.predict, real_stream(110.0, pilot="mission")))
    assert twin.stats["reanchor:mode"] == 2  # the mission goes ALT_HOLD → STABILIZE → ALT_HOLD once


def test_nominal_residual_is_bounded_and_does_not_grow() -> None:
    real = BASE.randomised(np.random.default_rng(11))
    twin = Twin(BASE, TwinSettings(reanchor_period=10.0))
    quarters: list[dict[str, list[float]]] = [{} for _ in range(4)]
    period = 110.0  # the mission profile's own period: each quarter flies the same manoeuvres
    for real_t in real_stream(4 * period, params=real, seed=2):
        pred = twin.predict(real_t)
        if pred is None or pred.reanchored:
            continue
        q = quarters[min(3, int(real_t.t // period))]
        for name in ("depth", "yaw", "servo1", "servo5"):
            obs = real_t.get(name)
            if obs is not None:
                d = pred.values[name].value - obs
                q.setdefault(name, []).append(wrap_angle(d) if name == "yaw" else d)
    for name in ("depth", "yaw", "servo1", "servo5"):
        first, last = rms(quarters[0][name]), rms(quarters[3][name])
        assert last < 2.0 * first + 1e-6, f"{name}: {first} then {last}"
    assert rms(quarters[3]["depth"]) < 0.3


def test_a_dead_thruster_still_shows_through_the_reanchoring() -> None:
    real = BASE.randomised(np.random.default_rng(5))
    nominal = residuals(Twin(BASE, TwinSettings()), real_stream(60.0, params=real, seed=4))
    twin = Twin(BASE, TwinSettings())
    faulty = residuals(twin, real_stream(60.0, params=real, seed=4, faults=("thruster_failure:thruster=1",)))
    assert rms(faulty["servo1"]) > 2.0 * rms(nominal["servo1"])
    assert rms(faulty["yaw"]) > 1.5 * rms(nominal["yaw"])
    assert twin.stats["reanchor:scheduled"] <= 6  # the fault drove no extra re-anchors


# --- bad input --------------------------------------------------------------------------------------


def stream_list(seconds: float = 10.0) -> list[Telemetry]:
    return list(real_stream(seconds, pilot="hover"))


def test_out_of_order_samples_are_dropped_with_one_line(caplog: pytest.LogCaptureFixture) -> None:
    samples = stream_list()
    twin = Twin(BASE, TwinSettings())
    for real in samples[:50]:
        twin.predict(real)
    with caplog.at_level(logging.WARNING, "aura.twin"):
        for old in samples[40:45]:
            assert twin.predict(old) is None
    assert twin.stats["dropped:out_of_order"] == 5
    assert sum("older than the last one" in r.message for r in caplog.records) == 1
    assert twin.predict(samples[50]) is not None
    assert twin.reanchors == 1


def with_values(real: Telemetry, **values: float) -> Telemetry:
    readings = dict(real.values)
    for name, value in values.items():
        readings[name] = msgspec.structs.replace(real.values[name], value=value)
    return msgspec.structs.replace(real, values=readings)


def test_nan_values_count_as_missing_and_never_storm(caplog: pytest.LogCaptureFixture) -> None:
    twin = Twin(BASE, TwinSettings(reanchor_period=5.0))
    with caplog.at_level(logging.WARNING, "aura.twin"):
        for real in stream_list(20.0):
            pred = twin.predict(with_values(real, depth=math.nan, pilot_throttle=math.inf, yaw=math.nan))
            assert pred is not None
            assert all(math.isfinite(r.value) for r in pred.values.values())
    assert twin.reanchors == 1 + 3  # the start and the schedule (5, 10, 15 s), nothing more
    assert len([r for r in caplog.records if "treated as missing" in r.message]) == 1


def test_an_unknown_mode_falls_back_to_the_real_servos(caplog: pytest.LogCaptureFixture) -> None:
    twin = Twin(BASE, TwinSettings())
    samples = stream_list()
    with caplog.at_level(logging.WARNING, "aura.twin"):
        for real in samples[:20]:
            twin.predict(real)
        for real in samples[20:60]:
            pred = twin.predict(msgspec.structs.replace(real, mode="POSHOLD", mode_number=16))
            assert pred is not None and pred.mode == "POSHOLD"
            assert "servo1" not in pred.values
    assert len([r for r in caplog.records if "POSHOLD" in r.message]) == 1
    assert twin.stats["reanchor:mode"] == 1
    back = twin.predict(samples[60])
    assert back is not None and "servo1" in back.values


def test_a_frame_mismatch_is_refused_with_one_line(caplog: pytest.LogCaptureFixture) -> None:
    twin = Twin(BASE, TwinSettings())
    with caplog.at_level(logging.WARNING, "aura.twin"):
        for real in stream_list(2.0):
            assert twin.predict(msgspec.structs.replace(real, frame="vectored_6dof")) is None
    assert len([r for r in caplog.records if "frame" in r.message]) == 1
    with pytest.raises(ValueError, match="does not match"):
        Twin(BASE, TwinSettings(frame="vectored_6dof"))


def test_gaps_restarts_and_empty_samples() -> None:
    samples = stream_list(20.0)
    twin = Twin(BASE, TwinSettings(reanchor_period=0.0))
    for real in samples[:30]:
        twin.predict(real)
    pred = twin.predict(samples[100])  # 7 s of silence
    assert pred is not None and pred.reanchored and twin.stats["reanchor:gap"] == 1
    restarted = msgspec.structs.replace(samples[0], t=0.5)
    pred = twin.predict(restarted)
    assert pred is not None and pred.reanchored and twin.stats["reanchor:restart"] == 1
    empty = Telemetry(t=0.6, mode=None, armed=None, values={})
    pred = twin.predict(empty)
    assert pred is not None and not pred.reanchored and "depth" in pred.values


def test_stale_values_are_not_adopted_on_a_reanchor() -> None:
    twin = Twin(BASE, TwinSettings(max_age=0.5))
    real = stream_list(1.0)[0]
    stale = dict(real.values)
    stale["depth"] = Reading(value=42.0, msg="GLOBAL_POSITION_INT", field="relative_alt", unit="m", age=3.0)
    pred = twin.predict(msgspec.structs.replace(real, values=stale))
    assert pred is not None and pred.reanchored and pred.values["depth"].value != 42.0


def test_settings_are_validated_when_loaded() -> None:
    assert load_section("twin", TwinSettings, overrides={"input": "servo"}, environ={}).input == "servo"
    for bad in ({"input": "telepathy"}, {"max_gap": 0.5, "reanchor_min_interval": 1.0}, {"anchor": ["colour"]},
                {"reanchor_period": 0.5}):
        with pytest.raises(ConfigError):
            load_section("twin", TwinSettings, overrides=bad, environ={})


def test_a_heavy_twin_predicts_its_eight_outputs() -> None:
    heavy = load_params("heavy_vonbenzon2022")
    sim = Simulation(heavy.randomised(np.random.default_rng(2)), pilot="transit", seed=5)
    link = LinkModel(frame="vectored_6dof")
    twin = Twin(heavy, TwinSettings(params="heavy_vonbenzon2022", frame="vectored_6dof"))
    preds = [p for s in sim.run(20.0) if (r := link(s)) is not None and (p := twin.predict(r)) is not None]
    assert len(preds) == 200
    assert set(SERVO_CHANNELS) <= set(preds[-1].values)
    assert preds[-1].values["servo1"].value < 1450.0  # forward flight: the front pair runs in reverse


def test_a_silent_link_is_not_predicted_and_its_end_reanchors(caplog: pytest.LogCaptureFixture) -> None:
    samples = stream_list(10.0)
    twin = Twin(BASE, TwinSettings(reanchor_period=0.0))
    for real in samples[:20]:
        twin.predict(real)
    with caplog.at_level(logging.WARNING, "aura.twin"):
        for _ in range(10):
            assert twin.predict(msgspec.structs.replace(samples[19], link="silent")) is None
    assert len([r for r in caplog.records if "silent" in r.message]) == 1
    back = twin.predict(samples[25])
    assert back is not None and back.reanchored and twin.stats["reanchor:link"] == 1
    assert twin.predict(samples[26]) is not None and twin.reanchors == 2


def test_a_mode_number_alone_names_the_mode() -> None:
    twin = Twin(BASE, TwinSettings())
    real = stream_list(1.0)[0]
    pred = twin.predict(msgspec.structs.replace(real, mode=None, mode_number=0))
    assert pred is not None and pred.mode == "STABILIZE"
    pred = twin.predict(msgspec.structs.replace(real, t=real.t + 0.1, mode=None, mode_number=None))
    assert pred is not None and pred.mode == "STABILIZE"  # no news: the mode holds


def test_releasing_the_yaw_stick_makes_the_twin_capture_the_real_heading() -> None:
    import dataclasses

    weak = dataclasses.replace(BASE, thrust_scale=0.8)  # turns slower than the twin's model
    held: dict[bool, list[float]] = {}
    for on_release in (True, False):
        twin = Twin(BASE, TwinSettings(reanchor_period=0.0, retarget_on_release=on_release))
        held[on_release] = []
        adopted = []
        for real in real_stream(27.0, params=weak, pilot="yaw", fast=True, quiet=True):
            pred = twin.predict(real)
            if pred is not None and pred.adopted:
                adopted.append((pred.adopted, round(real.t)))
            observed = real.get("yaw")
            if pred is not None and observed is not None and real.t >= 20.0:  # heading hold after the turn
                held[on_release].append(abs(wrap_angle(pred.values["yaw"].value - observed)))
        assert twin.stats["retarget:yaw"] == (1 if on_release else 0)  # one release, at 18 s
        assert twin.reanchors == 1  # only the start: a release is not a re-anchor
        assert adopted == ([(["yaw"], 18)] if on_release else [])  # the sample says so, for the detector
    assert max(held[False]) > math.radians(3.0)  # its own heading, where the turn left it
    assert max(held[True]) < math.radians(1.0)
    assert "release" in Twin(BASE, TwinSettings(retarget_on_release=True)).policy
    assert "release" not in Twin(BASE, TwinSettings()).policy  # off by default: the shipped models are made without
