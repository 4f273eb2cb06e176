import math
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import binom

from aura.common.schemas import Control
from aura.services.detector.config import DetectorSettings
from aura.services.detector.detector import Detector, chi2_threshold
from aura.services.detector.residuals import default_channels

CH = default_channels("vectored")
DT = 0.04


def ids() -> object:
    n = iter(range(1, 1000))
    return lambda t: f"ev{next(n)}"


def detector(model, **kw) -> Detector:
    settings = DetectorSettings(settling_s=0.0, **kw)
    return Detector(model, settings, new_id=ids())  # type: ignore[arg-type]


def run(det, make_pair, rows, t0=0.0, **kw):
    out = []
    for i, r in enumerate(rows):
        out.append(det.step(*make_pair(t0 + i * DT, r, **kw)))
    return out


def test_exceedances_follow_the_configured_probability(model, nominal, make_pair) -> None:
    p = 0.01
    det = detector(model, false_alarm_probability=p, persistence_k=1, persistence_n=1, rearm_s=0.0)
    rows = nominal(4000, 11)
    steps = run(det, make_pair, rows)
    hits = sum(s.exceed for s in steps)
    lo, hi = binom.ppf([0.0005, 0.9995], len(rows), p)
    assert lo <= hits <= hi
    assert steps[0].threshold == pytest.approx(chi2_threshold(p, len(CH)))
    assert steps[0].dof == len(CH)


def test_one_spike_never_triggers_but_a_step_gives_one_event(model, nominal, make_pair) -> None:
    det = detector(model, persistence_k=3, persistence_n=5, rearm_s=1.0, evidence=[])  # the plain k-of-n
    rows = nominal(600, 3)
    rows[100, CH.index("servo1")] += 400.0  # one wild sample
    fault = CH.index("yaw_rate")
    rows[300:400, fault] += 0.3  # a 20 sigma step for 4 s
    steps = run(det, make_pair, rows)
    events = [s.anomaly for s in steps if s.anomaly is not None]
    assert len(events) == 1
    ev = events[0]
    assert ev.onset_t == pytest.approx(300 * DT)
    assert ev.detected_t == pytest.approx(302 * DT)
    assert ev.dof == len(CH)
    assert ev.md2 > ev.threshold
    assert 0.0 <= ev.p_value < 1e-6
    assert max(ev.contributions, key=ev.contributions.get) == "yaw_rate"
    assert sum(ev.contributions.values()) == pytest.approx(1.0)
    ended = [s for s in steps if s.ended == ev.id]
    assert len(ended) == 1 and ended[0].t >= 400 * DT + 1.0 - 1e-9


def test_signature_speaks_mavlink(model, make_pair) -> None:
    det = detector(model, persistence_k=1, persistence_n=1)
    r = np.zeros(len(CH))
    r[CH.index("yaw")] = math.radians(-30.0)
    r[CH.index("servo3")] = 120.0
    steps = [det.step(*make_pair(i * DT, r, twin_extra={"yaw": math.radians(10.0)})) for i in range(3)]
    ev = steps[0].anomaly
    assert ev is not None
    sig = {e.channel: e for e in ev.signature}
    assert sig["servo3"].mavlink_msg == "SERVO_OUTPUT_RAW" and sig["servo3"].field == "servo3_raw"
    assert sig["servo3"].deviation == pytest.approx(120.0)
    # heading 10° expected, -20° (340°) observed: -30° across north, in degrees.
    assert sig["heading"].unit == "deg"
    assert sig["heading"].expected == pytest.approx(10.0)
    assert sig["heading"].observed == pytest.approx(340.0)
    assert sig["heading"].deviation == pytest.approx(-30.0)
    assert sig["depth"].mavlink_msg == "GLOBAL_POSITION_INT" and sig["depth"].field == "relative_alt"
    assert sig["depth"].expected == pytest.approx(-5000.0)
    assert ev.window_real and ev.window_real[-1].t == ev.detected_t
    assert len(ev.window_real) == len(ev.window_twin)


@pytest.mark.parametrize(
    ("kw", "reason"),
    [({"armed": False}, "disarmed"), ({"mode": "MOTOR_DETECT"}, "motor_detect"), ({"depth": 0.1}, "surface")],
)
def test_gates_hold_detection_off_and_are_reported(model, make_pair, kw, reason) -> None:
    det = detector(model, persistence_k=2, persistence_n=3)
    big = np.zeros(len(CH))
    big[CH.index("vn")] = 2.0
    gated = run(det, make_pair, [big] * 20, **kw)
    assert all(s.gated == reason and s.anomaly is None for s in gated)
    after = run(det, make_pair, [big] * 3, t0=20 * DT)
    ev = next(s.anomaly for s in after if s.anomaly is not None)
    assert ev.onset_t >= 20 * DT  # the event does not straddle the gate
    assert any(g.reason == reason and g.until == pytest.approx(20 * DT) for g in ev.gated)


def test_settling_after_a_mode_change(model, make_pair) -> None:
    det = Detector(model, DetectorSettings(settling_s=1.0, persistence_k=1, persistence_n=1), new_id=ids())
    zero = np.zeros(len(CH))
    first = run(det, make_pair, [zero] * 30)
    assert first[0].gated == "settling" and first[-1].gated is None
    changed = run(det, make_pair, [zero] * 30, t0=30 * DT, mode="STABILIZE")
    assert changed[0].gated == "settling"
    assert changed[24].gated == "settling" and changed[26].gated is None


def test_missing_channels_reduce_the_degrees_of_freedom(model, nominal, make_pair) -> None:
    det = detector(model)
    s = det.step(*make_pair(0.0, nominal(1, 5)[0], drop=("vn", "ve")))
    assert s.dof == len(CH) - 2
    assert s.threshold == pytest.approx(chi2_threshold(det.settings.false_alarm_probability, len(CH) - 2))
    assert math.isfinite(s.md2)


def test_nan_values_neither_crash_nor_adapt(model, make_pair) -> None:
    det = detector(model)
    det.control(Control(command="nominal", nominal=True))
    r = np.full(len(CH), math.nan)
    for i in range(50):
        s = det.step(*make_pair(i * DT, r))
        assert s.md2 is None and s.anomaly is None
    assert det.updates == 0


def test_adaptation_only_under_nominal_marks(model, nominal, make_pair) -> None:
    det = detector(model, alpha=0.01)
    shifted = nominal(600, 8)
    shifted[:, CH.index("depth")] += 0.02  # a slow environmental offset, under one sigma
    run(det, make_pair, shifted[:300])
    assert det.updates == 0
    assert np.array_equal(det.mu, model.mu)
    det.control(Control(command="nominal", nominal=True))
    run(det, make_pair, shifted[300:], t0=300 * DT)
    assert det.updates == 300 - det.settings.persistence_n
    assert det.mu[CH.index("depth")] > model.mu[CH.index("depth")] + 0.01
    np.linalg.cholesky(det.sigma)


def test_no_adaptation_on_an_event_until_it_is_marked_a_false_alarm(model, nominal, make_pair) -> None:
    det = detector(model, alpha=0.01, rearm_s=100.0)
    det.control(Control(command="nominal", nominal=True))
    rows = nominal(200, 9)
    rows[100:, CH.index("vd")] += 0.5
    steps = run(det, make_pair, rows)
    ev = next(s.anomaly for s in steps if s.anomaly is not None)
    before = det.updates
    assert 90 <= before <= 100  # nothing from onset on
    with pytest.raises(KeyError, match="unknown event"):
        det.control(Control(command="false_alarm", anomaly_id="nope"))
    assert det.updates == before
    msg = det.control(Control(command="false_alarm", anomaly_id=ev.id))
    assert "false alarm" in msg
    assert det.updates == before + 100
    assert det.mu[CH.index("vd")] > model.mu[CH.index("vd")] + 0.1


def test_state_survives_a_restart_and_a_foreign_state_is_refused(tmp_path: Path, model, nominal, make_pair) -> None:
    path = tmp_path / "state.json"
    det = detector(model, alpha=0.05, state_file=str(path), save_every_s=1.0)
    det.control(Control(command="nominal", nominal=True))
    run(det, make_pair, nominal(200, 10) + 0.01)
    det.save_state(path)
    again = detector(model, state_file=str(path))
    assert again.load_state(path)
    assert np.allclose(again.mu, det.mu) and again.nominal and again.updates == det.updates
    other = model.__copy__()
    other.reanchor = "never"
    foreign = detector(other)
    assert not foreign.load_state(path)
    assert np.array_equal(foreign.mu, other.mu)
    path.write_bytes(path.read_bytes()[:40])
    assert not detector(model).load_state(path)


def test_model_for_another_twin_setup_is_refused(model) -> None:
    from aura.services.detector.model import ModelError

    with pytest.raises(ModelError, match="twin mode"):
        Detector(model, DetectorSettings(twin_mode="servo"))
    with pytest.raises(ModelError, match="frame"):
        Detector(model, DetectorSettings(frame="vectored_6dof"))


def _with_sticks(pair, yaw: float = 1500.0):
    from aura.common.channels import CHANNELS, PILOT_CHANNELS
    from aura.common.schemas import Reading

    real, twin = pair
    for name in PILOT_CHANNELS:
        ch = CHANNELS[name]
        value = yaw if name == "pilot_yaw" else 1500.0
        real.values[name] = Reading(value=value, msg="RC_CHANNELS", field=ch.field, unit="us")
    return real, twin


def test_regimes_follow_the_pilot_and_pick_their_own_statistics(model, nominal, make_pair) -> None:
    from aura.services.detector.model import Accumulator, fit
    from aura.services.detector.regimes import RegimeTracker

    tracker = RegimeTracker(transient_s=1.0)
    seen = []
    for i in range(40):
        stick = 1650.0 if 10 <= i < 30 else 1500.0
        seen.append(tracker.regime(_with_sticks(make_pair(i * 0.1), yaw=stick)[0]))
    assert seen[:10] == ["steady"] * 10
    assert seen[10:20] == ["transient"] * 10 and seen[20:30] == ["manoeuvre"] * 10
    assert seen[30:] == ["transient"] * 10
    real, _ = make_pair(0.0)
    assert RegimeTracker().regime(real) is None  # no pilot channels: unknown

    # A model whose `transient` residuals are ten times wider: a 5 sigma (steady) step is an anomaly at
    # rest but not right after a stick change.
    wide = Accumulator(len(CH))
    wide.add(nominal(20000, 1) * 10.0)
    calm = Accumulator(len(CH))
    calm.add(nominal(20000, 2))
    pooled = Accumulator(len(CH))
    pooled.merge(wide)
    pooled.merge(calm)
    m = fit(pooled, CH, frame="vectored", twin_mode="pilot", reanchor="period=10s", shrinkage=0.0,
            regimes={"transient": wide, "steady": calm}, transient_s=5.0)
    assert set(m.regimes) == {"transient", "steady"}
    det = detector(m)
    step = np.zeros(len(CH))
    step[CH.index("yaw_rate")] = 0.15
    at_rest = [det.step(*_with_sticks(make_pair(i * DT, step))) for i in range(5)]
    assert det.regime == "steady" and any(s.anomaly for s in at_rest)
    det2 = detector(m)
    det2.step(*_with_sticks(make_pair(0.0)))
    moving = [det2.step(*_with_sticks(make_pair((i + 1) * DT, step), yaw=1700.0)) for i in range(5)]
    assert det2.regime == "transient" and not any(s.anomaly for s in moving)


def test_regime_statistics_adapt_and_survive_a_restart(tmp_path: Path, nominal, make_pair) -> None:
    from aura.services.detector.model import Accumulator, fit

    accs = {}
    for i, name in enumerate(("steady:0", "steady:1")):
        accs[name] = Accumulator(len(CH))
        accs[name].add(nominal(5000, 20 + i))
    pooled = Accumulator(len(CH))
    for a in accs.values():
        pooled.merge(a)
    m = fit(pooled, CH, frame="vectored", twin_mode="pilot", reanchor="period=10s", regimes=accs,
            phase_edges=(0.0, 5.0))
    det = detector(m, alpha=0.05)
    det.control(Control(command="nominal", nominal=True))
    rows = nominal(100, 30) + 0.01
    for i, r in enumerate(rows):
        real, twin = _with_sticks(make_pair(i * 0.1, r))
        twin.reanchored = i == 0
        det.step(real, twin)
    assert det.regime == "steady:1"  # 9.9 s after the twin's re-anchor
    assert not np.array_equal(det.stats["steady:0"].mu, m.regimes["steady:0"].mean)
    assert not np.array_equal(det.stats["steady:1"].mu, m.regimes["steady:1"].mean)
    path = tmp_path / "state.json"
    det.save_state(path)
    again = detector(m)
    assert again.load_state(path)
    for name in ("pooled", "steady:0", "steady:1"):
        assert np.allclose(again.stats[name].mu, det.stats[name].mu)
        assert np.allclose(again.stats[name].sigma, det.stats[name].sigma)


def test_an_event_is_put_down_to_the_first_test_in_precedence_that_exceeds() -> None:
    from aura.services.detector.detector import PRECEDENCE, raised_by

    none = dict.fromkeys(PRECEDENCE, False)
    assert raised_by(none | {"depths": True, "response": True}) == "depths"
    assert raised_by(none | {"hold": True, "outputs": True, "depths": True}) == "hold"
    assert raised_by(dict.fromkeys(PRECEDENCE, True)) == "residual"
    assert raised_by(none | {"response": True}) == "response"
