"""Channels the detector is told not to test (`[detector] leave_out`): the marginal of the rest."""

import numpy as np
import pytest

from aura.services.detector.config import DetectorSettings
from aura.services.detector.detector import Detector
from aura.services.detector.model import ModelError, default_model, without

ATTITUDE = ["roll", "pitch", "roll_rate", "pitch_rate"]


def test_leaving_channels_out_is_the_marginal_of_the_others() -> None:
    base = default_model("vectored", twin_mode="servo")
    kept = without(base, ATTITUDE)
    assert kept.channels == [c for c in base.channels if c not in ATTITUDE]
    idx = [base.channels.index(c) for c in kept.channels]
    assert np.allclose(kept.sigma, base.sigma[np.ix_(idx, idx)])
    for name, rs in kept.regimes.items():
        assert np.allclose(np.asarray(rs.covariance), np.asarray(base.regimes[name].covariance)[np.ix_(idx, idx)])
    assert without(base, []) is base


def test_a_detector_that_leaves_out_the_attitude_does_not_alarm_on_it() -> None:
    model = default_model("vectored", twin_mode="servo")
    full = Detector(model, DetectorSettings(twin_mode="servo"))
    part = Detector(model, DetectorSettings(twin_mode="servo", leave_out=ATTITUDE))
    assert part.dim == full.dim - 4 and part.threshold < full.threshold
    r = np.zeros(full.dim)
    r[model.channels.index("pitch")] = 50.0 * float(np.sqrt(model.sigma[1, 1]))  # the twin pitched away
    assert full.md2(r)[0] > full.threshold
    assert part.md2(np.delete(r, [model.channels.index(c) for c in ATTITUDE]))[0] < 0.01 * part.threshold


def test_leaving_out_a_channel_the_model_lacks_is_refused() -> None:
    with pytest.raises(ModelError, match="not in the model"):
        Detector(default_model("vectored", twin_mode="servo"), DetectorSettings(twin_mode="servo", leave_out=["x"]))
