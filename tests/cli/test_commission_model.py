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


class _Step:
    def __init__(self, t: float, r: np.ndarray, md2: float, anomaly: object | None) -> None:
        self.t, self.residual, self.md2, self.threshold, self.anomaly = t, r, md2, 30.0, anomaly


class _Anomaly:
    def __init__(self, onset: float, detected: float) -> None:
        self.onset_t, self.detected_t = onset, detected


class _Detector:
    """The real detector's interface on (t, regime, residual) rows: MD² in the row's regime, an event on 3
    consecutive samples over the threshold (re-armed by one under it)."""

    def __init__(self, model: NormativeModel) -> None:
        self.model, self.regime, self.run, self.armed = model, POOLED, [], True

    def _stats(self) -> tuple[np.ndarray, np.ndarray]:
        rs = self.model.regimes.get(self.regime)
        return (self.model.mu, self.model.sigma) if rs is None else (np.asarray(rs.mean), np.asarray(rs.covariance))

    def step(self, real: tuple[float, str, np.ndarray], twin: object) -> _Step:
        t, self.regime, r = real
        mu, sigma = self._stats()
        m2 = float((r - mu) @ np.linalg.solve(sigma, r - mu))
        self.run = [*self.run, t] if m2 > 30.0 else []
        raised = _Anomaly(self.run[0], t) if len(self.run) >= 3 and self.armed else None
        self.armed = raised is None and (self.armed or not self.run)
        return _Step(t, r, m2, raised)

    def contributions(self, r: np.ndarray, regime: str) -> dict[str, float]:
        mu, sigma = self._stats()
        parts = np.maximum((r - mu) * np.linalg.solve(sigma, r - mu), 0.0)
        return {c: float(p / parts.sum()) for c, p in zip(self.model.channels, parts, strict=True)}


def test_only_the_regime_and_channel_whose_held_out_part_asks_are_widened() -> None:
    from aura.commission_model import held_out, regime_widening, scaled

    sums = {POOLED: _sums(0.01, 1)[POOLED], "steady": _sums(0.01, 2)[POOLED], "manoeuvre": _sums(0.01, 3)[POOLED]}
    model = _model(sums)
    rng = np.random.default_rng(4)
    # held out: steady as modelled; in the manoeuvre ve three times as spread (variance 9x), vn as modelled
    part = [(0.1 * i, "steady", rng.normal(0.0, 0.01, 2)) for i in range(3000)]
    part += [(300.0 + 0.1 * i, "manoeuvre", rng.normal(0.0, [0.01, 0.03])) for i in range(3000)]
    pairs = [[(row, None) for row in part]]
    before = held_out(model, pairs, _Detector)
    assert before.events["manoeuvre"] > 0 and before.events["steady"] == 0
    assert before.shares["manoeuvre"][1] > 3 * before.shares["manoeuvre"][0]  # ve carries it
    steps = (2.0, 4.0, 8.0, 16.0, 32.0, 64.0)
    _, f_whole, got = regime_widening(model, pairs, _Detector, steps=steps, share=1e-3)
    assert got.quiet(1e-3)
    assert np.all(f_whole["steady"] == 1.0) and np.all(f_whole[POOLED] == 1.0)
    assert np.all(f_whole["manoeuvre"] == f_whole["manoeuvre"][0]) and f_whole["manoeuvre"][0] >= 4.0
    cut, f_cut, got = regime_widening(model, pairs, _Detector, steps=steps, share=1e-3, per_channel=True)
    assert got.quiet(1e-3)
    assert f_cut["manoeuvre"][0] == 1.0 and f_cut["manoeuvre"][1] >= 4.0  # vn kept as sharp as it was
    cov = np.asarray(cut.regimes["manoeuvre"].covariance)
    own = np.asarray(model.regimes["manoeuvre"].covariance)
    assert cov[1][1] == pytest.approx(own[1][1] * f_cut["manoeuvre"][1])
    assert cov[0][1] == pytest.approx(own[0][1] * np.sqrt(f_cut["manoeuvre"][1]))  # the correlation kept
    assert cut.regimes["steady"] == model.regimes["steady"]
    # the fold floor is where each regime starts; a margin on top of what asked, and nowhere else
    _, f_start, _ = regime_widening(model, pairs, _Detector, steps=steps, share=1e-3, per_channel=True,
                                    start={POOLED: 1.5, "steady": 3.0}, margin=2.0)
    assert np.all(f_start["steady"] == 3.0) and np.all(f_start[POOLED] == 1.5)
    assert f_start["manoeuvre"][0] == 1.5 and f_start["manoeuvre"][1] == 2.0 * f_cut["manoeuvre"][1]
    assert scaled(model, {}) == model
