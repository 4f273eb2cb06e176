"""How a commissioned model is made from few minutes of logs: pulled toward a prior, floored by held-out logs."""

import msgspec
import numpy as np
import pytest

from aura.commission_model import (
    POOLED,
    ModelPolicy,
    apply,
    fold_inflation,
    inflated,
    mean_md2,
    toward_prior,
    unwidened,
)
from aura.services.detector.model import Accumulator, NormativeModel, fit, widened

CHANNELS = ("vn", "ve")


def _sums(spread: float, seed: int, n: int = 2000, regime: str | None = "manoeuvre") -> dict[str, Accumulator]:
    rows = np.random.default_rng(seed).normal(0.0, spread, size=(n, len(CHANNELS)))
    out = {POOLED: Accumulator(len(CHANNELS))}
    out[POOLED].add(rows)
    if regime is not None:
        out[regime] = Accumulator(len(CHANNELS))
        out[regime].add(rows)
    return out


def _model(sums: dict[str, Accumulator]) -> NormativeModel:
    rest = dict(sums)
    return fit(rest.pop(POOLED), CHANNELS, frame="vectored", twin_mode="servo", reanchor="none", regimes=rest)


def test_mean_md2_from_sums_is_the_mean_of_the_samples_md2() -> None:
    rows = np.random.default_rng(1).normal([0.1, -0.2], [0.3, 0.5], size=(500, 2))
    acc = Accumulator(2)
    acc.add(rows)
    mu, sigma = np.array([0.05, 0.0]), np.array([[0.1, 0.02], [0.02, 0.2]])
    d = rows - mu
    direct = float(np.mean(np.einsum("ij,jk,ik->i", d, np.linalg.inv(sigma), d)))
    assert mean_md2(acc, mu, sigma) == pytest.approx(direct, rel=1e-9)


def test_a_regime_with_few_samples_is_pulled_toward_the_prior_more_than_one_with_many() -> None:
    few, many = _sums(0.01, 1, n=120, regime="steady"), _sums(0.01, 2, n=12_000, regime="steady")
    prior = _model(_sums(0.1, 3, n=5000, regime="steady"))
    own_few, own_many = _model(few), _model(many)
    k = 600.0
    pulled_few, pulled_many = toward_prior(own_few, prior, k), toward_prior(own_many, prior, k)
    # 120 of its own against 600 of the prior's: mostly the prior; 12,000 against 600: mostly its own
    var = lambda m: float(np.asarray(m.regimes["steady"].covariance)[0][0])  # noqa: E731
    assert var(pulled_few) == pytest.approx((120 * var(own_few) + k * var(prior)) / (120 + k), rel=1e-9)
    assert var(pulled_few) > 0.7 * var(prior)
    assert var(pulled_many) < 0.1 * var(prior)
    assert pulled_few.mean == own_few.mean  # the fitted twin's own bias stays


def test_a_regime_the_logs_never_held_takes_the_priors_covariance() -> None:
    own = _model(_sums(0.01, 1, regime="steady"))
    prior = _model({**_sums(0.1, 2, regime="steady"), "manoeuvre": _sums(0.3, 3, regime=None)[POOLED]})
    assert "manoeuvre" not in own.regimes
    pulled = toward_prior(own, prior, 100.0)
    assert np.allclose(pulled.regimes["manoeuvre"].covariance, prior.regimes["manoeuvre"].covariance)
    assert pulled.regimes["manoeuvre"].mean == own.mean
    assert toward_prior(own, prior, 0.0) is own


def test_a_prior_of_other_channels_is_refused() -> None:
    own = _model(_sums(0.01, 1))
    other = msgspec.structs.replace(own, channels=["vn", "vd"])
    with pytest.raises(ValueError, match="channels"):
        toward_prior(own, other, 10.0)


def test_held_out_logs_wider_than_the_model_floor_its_covariance() -> None:
    # two alike logs and one twice as spread: held out, the wide one shows ~(2/1.4)^2 the spread its model claims
    logs = [_sums(0.01, 1), _sums(0.01, 2), _sums(0.02, 3)]
    ratios = fold_inflation(logs, _model)
    assert ratios["manoeuvre"] == pytest.approx(ratios[POOLED])
    assert 1.5 < ratios[POOLED] < 3.5
    alike = fold_inflation([_sums(0.01, 1), _sums(0.01, 2), _sums(0.01, 3)], _model)
    assert alike[POOLED] == pytest.approx(1.0, abs=0.1)
    assert fold_inflation(logs[:1], _model) == {}
    model = _model({POOLED: logs[0][POOLED], "manoeuvre": logs[0]["manoeuvre"]})
    up = inflated(model, {POOLED: 2.0, "manoeuvre": 0.5})
    assert np.allclose(up.sigma, 2.0 * model.sigma)
    # never narrowed: a ratio under 1 leaves the regime as it was
    assert np.allclose(up.regimes["manoeuvre"].covariance, model.regimes["manoeuvre"].covariance)


def test_the_prior_is_taken_as_made_not_as_widened_to_ship() -> None:
    prior = _model(_sums(0.1, 2))
    shipped = widened(prior, 25.0)
    assert np.allclose(unwidened(shipped).sigma, prior.sigma)
    assert unwidened(prior) is prior
    own = _model(_sums(0.01, 1))
    out = apply(ModelPolicy(prior_samples=1e9), own, prior=shipped, ratios={})
    assert np.allclose(out.sigma, prior.sigma, rtol=1e-5)
    assert apply(ModelPolicy(), own, prior=None, ratios={POOLED: 4.0}) is own
    with pytest.raises(ValueError, match="prior"):
        apply(ModelPolicy(prior_samples=10.0), own, prior=None, ratios={})


def test_a_prior_tighter_than_the_logs_is_a_floor_not_a_pull_unless_told() -> None:
    own = _model(_sums(0.1, 1, n=200, regime="steady"))
    prior = _model(_sums(0.01, 2, regime="steady"))  # a prior tighter than what the logs show
    floored = toward_prior(own, prior, 3000.0)
    pulled = toward_prior(own, prior, 3000.0, narrows=True)
    own_var = np.diag(np.asarray(own.regimes["steady"].covariance))
    assert np.all(np.diag(np.asarray(floored.regimes["steady"].covariance)) >= own_var * (1 - 1e-9))
    assert np.all(np.diag(np.asarray(pulled.regimes["steady"].covariance)) < 0.2 * own_var)


def test_a_floor_over_the_widening_never_narrows_what_the_widening_gave() -> None:
    from aura.commission_model import at_least

    got = at_least({POOLED: 1.5, "steady:0": 3.0}, 2.0, ["steady:0", "manoeuvre:1"])
    # the widening (2x) where a regime's held-out spread asks less, its own where it asks more; a regime the other
    # logs never showed takes the pooled ratio, then the widening
    assert got == {POOLED: 2.0, "steady:0": 3.0, "manoeuvre:1": 2.0}
    assert at_least({}, 1.0, ["steady:0"]) == {POOLED: 1.0, "steady:0": 1.0}
