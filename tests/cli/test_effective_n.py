"""What a regime's autocorrelated residuals are worth, and the variance bound that follows (aura.effective_n)."""

import re

import numpy as np
import pytest

from aura.commission_model import scaled
from aura.effective_n import (
    Effective,
    autocorrelation_time,
    correlation_shrinkage,
    effective,
    honest_factors,
    report,
    runs,
    shrunk,
    thin_regimes,
    variance_dof,
    variance_factor,
)
from aura.services.detector.detector import POOLED
from aura.services.detector.model import Accumulator, fit


def _ar1(n: int, phi: float, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    noise = rng.normal(size=n)
    out = np.empty(n)
    out[0] = noise[0] / np.sqrt(1.0 - phi**2)
    for i in range(1, n):
        out[i] = phi * out[i - 1] + noise[i]
    return out


def test_runs_are_the_contiguous_stretches_of_one_label() -> None:
    labels = ["a", "a", "b", "a", "b", "b", "a"]
    assert runs(labels, "a") == [slice(0, 2), slice(3, 4), slice(6, 7)]
    assert runs(labels, "b") == [slice(2, 3), slice(4, 6)]
    assert runs(labels, "c") == []


def test_white_noise_is_worth_its_sample_count() -> None:
    x = np.random.default_rng(0).normal(size=20_000)
    tau = autocorrelation_time([x])
    assert tau == pytest.approx(1.0, abs=0.1)
    assert variance_dof([x], tau) == pytest.approx(20_000, rel=0.1)


def test_an_ar1_series_is_worth_far_fewer_samples_than_its_length() -> None:
    """AR(1) at phi 0.9: tau (1 + phi) / (1 - phi) = 19; its variance estimate is worth n (1 - phi^2) / (1 + phi^2)
    = 6,300 of 60,000 samples."""
    phi = 0.9
    x = _ar1(60_000, phi, 1)
    tau = autocorrelation_time([x])
    assert tau == pytest.approx(19.0, rel=0.2)
    assert variance_dof([x], tau) == pytest.approx(60_000 * (1 - phi**2) / (1 + phi**2), rel=0.3)


def test_segments_are_not_joined_across_their_gaps() -> None:
    """Each short run is one value where the channel sits on a constant offset per run: as many as the runs."""
    rng = np.random.default_rng(2)
    segments = [np.full(30, rng.normal()) + 1e-3 * rng.normal(size=30) for _ in range(40)]
    tau = autocorrelation_time(segments)
    assert tau > 20.0
    assert 15.0 < variance_dof(segments, tau) < 80.0


def test_a_few_blocks_carrying_the_variance_are_worth_about_their_number() -> None:
    """Inside one regime, 5 strafe runs with a 10x spread among 200 quiet ones: the variance is the strafes'."""
    rng = np.random.default_rng(3)
    quiet = [0.1 * rng.normal(size=30) for _ in range(200)]
    loud = [rng.normal() * np.ones(30) + 0.1 * rng.normal(size=30) for _ in range(5)]
    segments = quiet[:100] + loud + quiet[100:]
    dof = variance_dof(segments, autocorrelation_time(segments))
    assert dof < 20.0
    assert variance_dof(quiet, autocorrelation_time(quiet)) > 1000.0


def test_the_variance_factor_falls_to_one_with_many_samples_and_grows_with_few() -> None:
    assert variance_factor(1e6) == pytest.approx(1.0, abs=0.01)
    assert 1.0 < variance_factor(1000) < 1.15
    assert variance_factor(20) > 1.6
    assert variance_factor(5) > 4.0
    assert variance_factor(2) > variance_factor(5) > variance_factor(20) > variance_factor(1000)


def test_effective_counts_per_regime_and_channel_and_the_factors_they_ask() -> None:
    """Two channels: vn white, ve an offset per run (a twin's sway error held for a strafe); the thin channel is
    ve, and only its variance is raised past the floor."""
    rng = np.random.default_rng(4)
    blocks, labels = [], []
    for i in range(60):
        regime = "manoeuvre:0" if i % 2 else "steady:0"
        blocks.append(np.column_stack([rng.normal(size=30), rng.normal() + 0.01 * rng.normal(size=30)]))
        labels += [regime] * 30
    rows = np.vstack(blocks)
    got = effective([(rows, labels)], ("vn", "ve"))
    assert set(got.n_eff) == {"steady:0", "manoeuvre:0", POOLED}
    assert got.samples["manoeuvre:0"] == 900
    n_vn, n_ve = got.n_eff["manoeuvre:0"]
    assert n_vn > 500.0
    assert n_ve < 60.0
    assert got.thinnest()["manoeuvre:0"][0] == "ve"
    factors = honest_factors(got, {POOLED: 1.0, "manoeuvre:0": 1.0}, ["manoeuvre:0", "steady:0", "transient:0"])
    assert factors["manoeuvre:0"][0] < 1.25 < factors["manoeuvre:0"][1]
    assert np.array_equal(factors["transient:0"], np.maximum(got.factors()[POOLED], 1.0))  # no own counts
    floored = honest_factors(got, {POOLED: 2.0}, ["manoeuvre:0"])
    assert floored["manoeuvre:0"][0] == 2.0  # the held-out widening still holds where the bound asks less
    assert floored["manoeuvre:0"][1] == pytest.approx(max(2.0, got.factors()["manoeuvre:0"][1]))
    said = report(got, factors, {POOLED: 1.0})
    line = next(line for line in said if "manoeuvre:0: 900 samples, ve worth" in line)
    assert re.search(r"widened .*ve \d", line)
    assert not any("transient:0" in line for line in said)  # no samples of its own to count
    lacking = report(got, {k: v for k, v in factors.items() if k != "steady:0"}, {POOLED: 1.0})
    assert not any("steady:0" in line for line in lacking)  # a regime the model does not hold is not said


def test_rows_with_a_missing_channel_break_a_run_and_are_not_counted() -> None:
    rows = np.random.default_rng(5).normal(size=(100, 2))
    rows[50, 1] = np.nan
    got = effective([(rows, ["steady:0"] * 100)], ("vn", "ve"))
    assert got.samples["steady:0"] == 99


def test_the_bound_scales_a_fitted_models_channel_and_keeps_its_correlations() -> None:
    rng = np.random.default_rng(6)
    rows = rng.multivariate_normal([0, 0], [[1.0, 0.5], [0.5, 1.0]], size=2000)
    pooled, regime = Accumulator(2), Accumulator(2)
    pooled.add(rows)
    regime.add(rows)
    model = fit(pooled, ("vn", "ve"), frame="vectored", twin_mode="servo", reanchor="none",
                regimes={"manoeuvre:0": regime}, phase_edges=(0.0,))
    out = scaled(model, {POOLED: np.array([1.0, 1.0]), "manoeuvre:0": np.array([1.0, 4.0])})
    before = np.asarray(model.regimes["manoeuvre:0"].covariance)
    after = np.asarray(out.regimes["manoeuvre:0"].covariance)
    assert after[1, 1] == pytest.approx(4.0 * before[1, 1])
    assert after[0, 0] == pytest.approx(before[0, 0])
    corr = after[0, 1] / np.sqrt(after[0, 0] * after[1, 1])
    assert corr == pytest.approx(before[0, 1] / np.sqrt(before[0, 0] * before[1, 1]))


def test_correlations_from_few_effective_samples_are_shrunk_and_from_many_are_not() -> None:
    assert correlation_shrinkage(1e5, 11) < 0.001
    assert correlation_shrinkage(11, 11) == pytest.approx(0.5)
    rng = np.random.default_rng(7)
    rows = rng.multivariate_normal([0, 0], [[1.0, 0.9], [0.9, 1.0]], size=3000)
    pooled, thin, thick = Accumulator(2), Accumulator(2), Accumulator(2)
    for acc in (pooled, thin, thick):
        acc.add(rows)
    model = fit(pooled, ("vn", "ve"), frame="vectored", twin_mode="servo", reanchor="none",
                regimes={"manoeuvre:0": thin, "steady:0": thick}, phase_edges=(0.0,))
    counts = Effective(("vn", "ve"), {}, {}, {"manoeuvre:0": np.array([2.0, 500.0]), "steady:0": np.array([1e5, 1e5]),
                                              POOLED: np.array([1e5, 1e5])})
    out = shrunk(model, counts)

    def corr(cov: object) -> float:
        c = np.asarray(cov)
        return float(c[0, 1] / np.sqrt(c[0, 0] * c[1, 1]))

    before = corr(model.regimes["manoeuvre:0"].covariance)
    assert corr(out.regimes["manoeuvre:0"].covariance) == pytest.approx(before * (1 - 0.5))  # its thinnest: 2
    assert corr(out.regimes["steady:0"].covariance) == pytest.approx(before, rel=1e-3)
    assert np.allclose(np.diag(out.regimes["manoeuvre:0"].covariance), np.diag(model.regimes["manoeuvre:0"].covariance))
    # a sample that breaks the correlation is no longer thousands of times as far as the model's noise
    x = np.array([1.0, -1.0]) - np.asarray(model.regimes["manoeuvre:0"].mean)
    md2 = [float(x @ np.linalg.solve(np.asarray(m.regimes["manoeuvre:0"].covariance), x)) for m in (model, out)]
    assert md2[1] < md2[0] / 3


def test_a_thin_regime_wider_than_the_pooled_gets_its_own_bounded_entry_and_a_quiet_one_does_not() -> None:
    """transient:1 (90 samples, too few for statistics of its own) is 3x as spread in vn as the pooled model and
    half in ve; steady:1 (90 samples) is quieter: only the first gets an entry, the pooled one widened in vn alone."""
    rng = np.random.default_rng(8)
    main = rng.normal(size=(3000, 2))
    loud = np.column_stack([3.0 * rng.normal(size=90), 0.5 * rng.normal(size=90)])
    quiet = 0.3 * rng.normal(size=(90, 2))
    rows = np.vstack([main, loud, quiet])
    labels = ["manoeuvre:0"] * 3000 + ["transient:1"] * 90 + ["steady:1"] * 90
    pooled, regime = Accumulator(2), Accumulator(2)
    pooled.add(rows)
    regime.add(main)
    model = fit(pooled, ("vn", "ve"), frame="vectored", twin_mode="servo", reanchor="none",
                regimes={"manoeuvre:0": regime}, phase_edges=(0.0, 3.0, 6.0))
    out = thin_regimes(model, effective([(rows, labels)], ("vn", "ve")))
    assert set(out.regimes) == {"manoeuvre:0", "transient:1"}
    cov, base = np.asarray(out.regimes["transient:1"].covariance), np.asarray(model.covariance)
    assert cov[0, 0] > 1.1 * float(np.mean(np.square(loud[:, 0]))) > 5.0 * base[0, 0]  # its own spread, bounded
    assert cov[1, 1] == pytest.approx(base[1, 1])  # quieter than the pooled, bound and all: left as it was
    assert out.regimes["transient:1"].samples == 90
    assert out.regimes["manoeuvre:0"] == model.regimes["manoeuvre:0"]
