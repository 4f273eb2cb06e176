import math
from pathlib import Path

import msgspec
import numpy as np
import pytest

from aura.common.channels import wrap_angle
from aura.services.detector.model import (
    Accumulator,
    ModelError,
    fit,
    load_model,
    parse_model,
    regularise,
)
from aura.services.detector.residuals import Pairer, ResidualBuilder, default_channels

from .conftest import base_state, telemetry

CH = default_channels("vectored")


def test_state_vector_per_frame() -> None:
    assert default_channels("vectored")[-1] == "servo6"
    assert default_channels("vectored_6dof")[-1] == "servo8"
    assert "heading" not in CH
    with pytest.raises(ValueError, match="unknown frame"):
        default_channels("quad")


def test_angles_wrap_and_missing_values_are_nan(make_pair) -> None:
    real, twin = make_pair(1.0)
    real.values["yaw"].value = math.radians(179.0)
    twin.values["yaw"].value = math.radians(-179.0)
    real.values["vn"].value = math.nan
    del real.values["ve"]
    real.values["vd"].age = 5.0
    r = ResidualBuilder(CH, max_age_s=1.0).build(real, twin)
    assert r[CH.index("yaw")] == pytest.approx(math.radians(-2.0))
    assert np.isnan(r[[CH.index("vn"), CH.index("ve"), CH.index("vd")]]).all()
    assert r[CH.index("depth")] == 0.0


def test_heading_wraps_at_360(make_pair) -> None:
    real, twin = make_pair(1.0)
    real.values["heading"].value = math.radians(359.0)
    twin.values["heading"].value = math.radians(1.0)
    r = ResidualBuilder(("heading",)).build(real, twin)
    assert math.degrees(r[0]) == pytest.approx(-2.0)


def _turn(builder: ResidualBuilder, *, seconds: float, compass_jump_at: float = math.inf,
          anchor_at: float = math.inf, adopt_at: float = math.inf) -> list[float]:
    """The heading residuals of a real vehicle turning at 0.55 rad/s beside a twin turning at 0.5, sampled at
    10 Hz; the compass may jump by 0.1 rad, the twin may re-anchor or adopt the real heading on the way."""
    out, real_yaw, twin_yaw = [], 0.0, 0.0
    for k in range(int(seconds * 10) + 1):
        t = 100.0 + k / 10
        if k:
            real_yaw, twin_yaw = real_yaw + 0.055, twin_yaw + 0.05
        state = dict(base_state(), pitch=0.05, roll=-0.03)
        shown = real_yaw + (0.1 if t - 100.0 >= compass_jump_at else 0.0)
        took = k == 0 or abs(t - 100.0 - anchor_at) < 1e-9 or abs(t - 100.0 - adopt_at) < 1e-9
        if took:
            twin_yaw = shown
        real = telemetry(t, {**state, "yaw": wrap_angle(shown), "yaw_rate": 0.55})
        twin = telemetry(t, {**state, "yaw": wrap_angle(twin_yaw), "yaw_rate": 0.5}, source="twin")
        twin.reanchored = took and abs(t - 100.0 - adopt_at) > 1e-9
        twin.adopted = ["yaw"] if abs(t - 100.0 - adopt_at) < 1e-9 else []
        out.append(float(builder.build(real, twin)[CH.index("yaw")]))
    return out


def test_rate_corrected_heading_leaves_out_what_the_yaw_rate_residual_explains() -> None:
    # Taken as it is, the heading residual sums the twin's turning error: 0.25 rad after 5 s of a fine turn.
    assert _turn(ResidualBuilder(CH), seconds=5.0)[-1] == pytest.approx(0.25)
    corrected = _turn(ResidualBuilder(CH, heading="rate_corrected"), seconds=5.0)
    assert max(abs(x) for x in corrected) < 0.005  # the rate residual explains it (tilt makes it 0.1 % off)
    # What the compass says and the gyros do not stays whole.
    jumped = _turn(ResidualBuilder(CH, heading="rate_corrected"), seconds=5.0, compass_jump_at=3.0)
    assert jumped[-1] == pytest.approx(0.1, abs=0.005)
    assert max(abs(x) for x in jumped[:30]) < 0.005


@pytest.mark.parametrize("event", ["anchor_at", "adopt_at"])
def test_the_integral_restarts_where_the_twin_takes_the_real_heading(event: str) -> None:
    # Without the restart the correction would subtract the error of a turn the residual no longer holds.
    out = _turn(ResidualBuilder(CH, heading="rate_corrected"), seconds=6.0, **{event: 3.0})
    assert max(abs(x) for x in out) < 0.005
    assert out[-1] == pytest.approx(0.0, abs=0.005)


def test_without_a_yaw_rate_for_too_long_the_corrected_heading_is_missing(make_pair) -> None:
    builder = ResidualBuilder(CH, max_age_s=1.0, heading="rate_corrected")
    yaw = CH.index("yaw")
    real, twin = make_pair(10.0)
    twin.reanchored = True
    builder.build(real, twin)
    gap = [builder.build(*make_pair(10.0 + k / 10, drop=("yaw_rate",)))[yaw] for k in range(1, 13)]
    assert not np.isnan(gap[:9]).any() and np.isnan(gap[-2:]).all()  # cannot say what the gyros explained
    assert math.isnan(builder.build(*make_pair(11.3))[yaw])  # nor once they are back, until the twin takes it
    real, twin = make_pair(11.4)
    twin.reanchored = True
    assert builder.build(real, twin)[yaw] == 0.0


def test_pairer_matches_either_order_and_gives_up_on_lonely_samples(make_pair) -> None:
    p = Pairer(tolerance_s=0.005)
    r1, t1 = make_pair(1.0)
    r2, t2 = make_pair(1.1)
    assert p.feed(t1).pairs == []
    got = p.feed(r1).pairs
    assert got == [(r1, t1)]
    assert p.feed(r2).pairs == []
    assert p.feed(t2).pairs == [(r2, t2)]
    lonely_twin = make_pair(1.2)[1]
    p.feed(lonely_twin)
    late, _ = make_pair(2.0)
    result = p.feed(late)
    assert result.unpaired_twin == [lonely_twin]
    assert result.pairs == []


def test_pairer_waits_for_a_twin_that_is_behind_and_lets_go_when_told(make_pair) -> None:
    p = Pairer(tolerance_s=0.005, max_waiting=50)
    pairs = [make_pair(k / 10) for k in range(40)]
    for real, _ in pairs:  # a log replayed faster than the twin predicts: 4 s of vehicle time ahead
        assert p.feed(real).unpaired_real == []
    assert [got for _, twin in pairs[:30] for got in p.feed(twin).pairs] == [(r, w) for r, w in pairs[:30]]
    assert p.waiting("real") == 10
    assert p.give_up("real") == [r for r, _ in pairs[30:]] and p.waiting("real") == 0
    for k in range(60):  # a partner that never comes holds at most max_waiting samples
        p.feed(make_pair(10 + k / 10)[0])
    assert p.waiting("real") == 50


def test_fit_recovers_the_moments(nominal) -> None:
    rows = nominal(40000, 1) + 0.5
    acc = Accumulator(len(CH))
    half = len(rows) // 2
    acc.add(rows[:half])
    other = Accumulator(len(CH))
    other.add(rows[half:])
    acc.merge(other)
    m = fit(acc, CH, frame="vectored", twin_mode="pilot", reanchor="never", shrinkage=0.0)
    assert np.allclose(m.mu, rows.mean(axis=0))
    assert np.allclose(np.diag(m.sigma), rows.var(axis=0, ddof=1), rtol=1e-6)
    assert m.provenance.samples == len(rows)


def test_incomplete_rows_are_not_accumulated(nominal) -> None:
    rows = nominal(10, 2)
    rows[3, 4] = math.nan
    acc = Accumulator(len(CH))
    assert acc.add(rows) == 9


def test_regularise_makes_a_singular_covariance_positive_definite() -> None:
    x = np.random.default_rng(0).standard_normal((100, 1))
    cov = np.cov(np.hstack([x, x, 2 * x]).T)  # rank one
    with pytest.raises(np.linalg.LinAlgError):
        np.linalg.cholesky(cov)
    reg = regularise(cov, shrinkage=0.01, min_std=np.full(3, 1e-3))
    np.linalg.cholesky(reg)
    assert np.allclose(np.diag(reg), np.diag(cov))


def test_model_round_trip_and_mismatch_is_refused(tmp_path: Path, model) -> None:
    path = tmp_path / "m.json"
    model.save(path)
    again = load_model(path)
    assert again.channels == model.channels
    assert np.allclose(again.sigma, model.sigma)
    again.check(channels=CH, frame="vectored", twin_mode="pilot", reanchor="period=10s")
    with pytest.raises(ModelError, match=r"frame 'vectored'.*twin mode 'pilot'"):
        again.check(frame="vectored_6dof", twin_mode="servo")
    with pytest.raises(ModelError, match="state vector"):
        again.check(channels=CH[:-1])


def test_bad_model_files_are_refused(tmp_path: Path, model) -> None:
    path = tmp_path / "m.json"
    model.save(path)
    data = path.read_bytes()
    with pytest.raises(ModelError, match="not a usable"):
        parse_model(data[: len(data) // 2])
    raw = model.covariance
    bad = [[0.0] * len(raw) for _ in raw]
    as_dict = msgspec.to_builtins(model)
    as_dict["covariance"] = bad
    with pytest.raises(ModelError, match="positive definite"):
        parse_model(msgspec.json.encode(as_dict))
    as_dict["covariance"] = raw
    as_dict["mean"] = [math.nan] * len(raw)
    with pytest.raises(ModelError):
        parse_model(msgspec.json.encode(as_dict).replace(b"NaN", b"null"))
    as_dict["mean"] = model.mean
    as_dict["heading"] = "smoothed"
    with pytest.raises(ModelError, match="unknown heading residual 'smoothed'"):
        parse_model(msgspec.json.encode(as_dict))
    with pytest.raises(ModelError, match="cannot read"):
        load_model(tmp_path / "absent.json")


def test_a_model_says_how_its_heading_residual_was_built_and_the_detector_builds_it_so(model) -> None:
    from aura.services.detector.detector import Detector

    as_dict = msgspec.to_builtins(model)
    del as_dict["heading"]  # a file from before the field: its residuals took the heading as it is
    old = parse_model(msgspec.json.encode(as_dict))
    assert old.heading == "integrated"
    corrected = msgspec.structs.replace(model, heading="rate_corrected")
    assert _turn(Detector(old).builder, seconds=5.0)[-1] == pytest.approx(0.25)
    assert abs(_turn(Detector(corrected).builder, seconds=5.0)[-1]) < 0.005
