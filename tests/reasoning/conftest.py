"""Fixtures for the reasoning tests."""

from collections.abc import Callable

import pytest

from aura.common.samples import build
from aura.common.schemas import Anomaly

MakeAnomaly = Callable[..., Anomaly]


@pytest.fixture
def make_anomaly() -> MakeAnomaly:
    return build
