"""Fixtures for the reasoning tests."""

from collections.abc import Callable

import pytest

from aura.common.schemas import Anomaly
from aura.lab.fakes.samples import build

MakeAnomaly = Callable[..., Anomaly]


@pytest.fixture
def make_anomaly() -> MakeAnomaly:
    return build
