import math

import numpy as np
import pytest

from aura.services.detector.debounce import Debouncer
from aura.services.detector.detector import chi2_sf, chi2_threshold
from aura.services.detector.evidence import EvidenceDebouncer, chi2_evidence, evidence

from .test_detector import CH, DT, detector, run


def test_evidence_is_the_largest_ratio_capped_at_k() -> None:
    assert evidence((None, 0.4, float("nan")), 3) == 0.4
    assert evidence((2.7, 1.1), 3) == 2.7
    assert evidence((50.0, math.inf), 3) == 3.0
    assert evidence((), 3) == 0.0
    assert evidence((-2.0,), 3) == 0.0


@pytest.mark.parametrize("dof", [1, 2, 6, 17])
def test_chi2_evidence_is_the_p_value_on_the_threshold_scale(dof: int) -> None:
    p = 1e-8
    th = chi2_threshold(p, dof)
    assert chi2_evidence(th, dof, p) == pytest.approx(1.0, rel=1e-6)
    assert chi2_evidence(float(dof), dof, p) < 0.1  # a statistic at its mean says next to nothing
    assert chi2_evidence(1e5, dof, p) == math.inf
    if dof == 2:  # on two degrees of freedom the ratio is the evidence exactly, as the other tests take it
        assert chi2_evidence(2.4 * th, dof, p) == pytest.approx(2.4, rel=1e-6)
        assert chi2_sf(2 * th, 2) == pytest.approx(p**2, rel=1e-6)


def test_without_evidence_it_is_the_k_of_n() -> None:
    rng = np.random.default_rng(5)
    plain, weighed = Debouncer(3, 5, 0.3), EvidenceDebouncer(3, 5, 0.3, min_count=2)
    got_plain, got_weighed = [], []
    for i, x in enumerate(rng.random(3000) < 0.3):
        t = i * 0.1
        got_plain.append(plain.update(t, bool(x)))
        got_weighed.append(weighed.update(t, bool(x)))
    assert sum(g is not None for g in got_plain) > 10
    assert got_plain == got_weighed


def test_never_later_than_the_k_of_n() -> None:
    rng = np.random.default_rng(9)
    ratio = rng.exponential(0.6, 4000)  # statistics over thresholds, about 19% exceeding
    plain, weighed = Debouncer(3, 5, 0.0), EvidenceDebouncer(3, 5, 0.0)
    first_plain = first_weighed = None
    for i, r in enumerate(ratio):
        tp, tw = plain.update(i * 0.1, r > 1.0), weighed.update(i * 0.1, r > 1.0, float(r))
        first_plain = first_plain if first_plain is not None or tp is None else tp.detected_t
        first_weighed = first_weighed if first_weighed is not None or tw is None else tw.detected_t
    assert first_plain is not None and first_weighed is not None
    assert first_weighed <= first_plain


def test_one_overwhelming_sample_needs_a_second() -> None:
    d = EvidenceDebouncer(3, 5, 1.0, min_count=2)
    assert d.update(0.0, True, 1e6) is None  # one sample, however far past, never raises
    trig = d.update(0.1, True, 1.0)
    assert trig is not None and (trig.onset_t, trig.detected_t) == (0.0, 0.1)


def test_evidence_below_the_threshold_counts_only_beside_exceedances() -> None:
    d = EvidenceDebouncer(3, 5, 1.0)
    for i in range(20):
        assert d.update(i * 0.1, False, 0.95) is None  # however close, no exceedance raises nothing
    # a statistic climbing to its threshold: 0.5 and 0.9 of it, then two exceedances at 1.1 and 1.5 make 4.0
    d = EvidenceDebouncer(3, 5, 1.0)
    assert [d.update(0.1 * i, r > 1.0, r) for i, r in enumerate((0.5, 0.9, 1.1))] == [None, None, None]
    trig = d.update(0.3, True, 1.5)
    assert trig is not None and (trig.onset_t, trig.detected_t) == (pytest.approx(0.2), 0.3)
    # the same two exceedances without what came before sum to 2.6 < 3: the k-of-n's third sample
    d = EvidenceDebouncer(3, 5, 1.0)
    assert d.update(0.0, True, 1.1) is None and d.update(0.1, True, 1.5) is None
    assert d.update(0.2, True, 1.0) is not None
    with pytest.raises(ValueError, match="min_count"):
        EvidenceDebouncer(3, 5, 1.0, min_count=4)


def test_a_far_step_is_raised_a_sample_sooner_and_a_spike_still_never(model, nominal, make_pair) -> None:
    rows = nominal(600, 3)
    rows[100, CH.index("servo1")] += 400.0  # one wild sample
    rows[300:400, CH.index("yaw_rate")] += 0.3  # a 20 sigma step: far past the threshold
    found = {}
    for tests in ([], ["residual"], None):
        kwargs = {} if tests is None else {"evidence": tests}
        det = detector(model, persistence_k=3, persistence_n=5, rearm_s=1.0, **kwargs)
        events = [s.anomaly for s in run(det, make_pair, rows) if s.anomaly is not None]
        found[str(tests)] = [(round(e.onset_t / DT), round(e.detected_t / DT)) for e in events]
    assert found["[]"] == [(300, 302)]
    assert found["['residual']"] == [(300, 301)]  # and the spike at 100 raised nothing
    # by default the residual test, which reads the twin, keeps the k-of-n (its misfit's false alarms)
    assert found["None"] == [(300, 302)]
