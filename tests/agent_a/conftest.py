"""Fixtures for Agent A's tests."""

from collections.abc import Callable

import pytest

from aura.common.schemas import Anomaly
from aura.services.agent_a.samples import build

MakeAnomaly = Callable[..., Anomaly]


@pytest.fixture
def make_anomaly() -> MakeAnomaly:
    return build
