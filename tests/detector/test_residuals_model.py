import math
from pathlib import Path

import msgspec
import numpy as np
import pytest

from aura.services.detector.model import (
    Accumulator,
    ModelError,
    fit,
    load_model,
    parse_model,
    regularise,
)
from aura.services.detector.residuals import Pairer, ResidualBuilder, default_channels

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


def test_pairer_matches_either_order_and_gives_up_on_lonely_samples(make_pair) -> None:
    p = Pairer(tolerance_s=0.005, timeout_s=0.5)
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
    with pytest.raises(ModelError, match="cannot read"):
        load_model(tmp_path / "absent.json")
