"""The shipped model for a twin driven by a real autopilot's outputs, and widening a model."""

import numpy as np
import pytest

from aura.services.detector.config import DetectorSettings
from aura.services.detector.detector import Detector
from aura.services.detector.model import ModelError, default_model, widened


def test_the_servo_default_is_for_a_servo_driven_twin() -> None:
    model = default_model("vectored", twin_mode="servo")
    assert model.twin_mode == "servo"
    assert not any(c.startswith("servo") for c in model.channels)  # the outputs drive the twin: not predicted
    assert "--widen" in model.provenance.command
    Detector(model, DetectorSettings(twin_mode="servo"))
    with pytest.raises(ModelError, match="twin mode"):
        Detector(model, DetectorSettings(twin_mode="pilot"))


def test_widening_scales_every_covariance_and_says_so() -> None:
    base = default_model("vectored")
    wide = widened(base, 4.0)
    assert np.allclose(wide.sigma, 4.0 * base.sigma)
    name = next(iter(base.regimes))
    assert np.allclose(np.asarray(wide.regimes[name].covariance), 4.0 * np.asarray(base.regimes[name].covariance))
    assert wide.provenance.command.endswith("--widen 4")
    r = np.full(len(base.channels), 0.0)
    r[0] = 3.0 * float(np.sqrt(base.sigma[0, 0]))
    assert Detector(wide).md2(r)[0] == pytest.approx(Detector(base).md2(r)[0] / 4.0, rel=1e-6)
    with pytest.raises(ModelError):
        widened(base, 0.0)
