"""Fixtures for the reasoning tests."""

from collections.abc import Callable, Iterable

import pytest

from aura.common.schemas import Anomaly
from aura.lab.fakes.samples import build

MakeAnomaly = Callable[..., Anomaly]


@pytest.fixture
def make_anomaly() -> MakeAnomaly:
    return build


FirstRaised = Callable[[str, str, Iterable[int], str], Anomaly]


@pytest.fixture(scope="session")
def first_raised() -> FirstRaised:
    """The first anomaly that one test (`Anomaly.test`) raised among dives of a fault in a pilot profile, one dive a
    seed, flown as `aura bench paper` flies them."""
    from aura.lab.bench.paper import ScenarioSpec, detect

    class Quiet:
        def put(self, key: str, payload: object) -> None:
            pass

    def first(fault: str, profile: str, seeds: Iterable[int], test: str) -> Anomaly:
        raised = (detect(ScenarioSpec(fault=fault, profile=profile, seed=seed), Quiet())  # type: ignore[arg-type]
                  for seed in seeds)
        anomaly = next((a for a in raised if a is not None and a.test == test), None)
        assert anomaly is not None, f"the {test} test raised none of {fault}'s dives in {profile}"
        return anomaly

    return first
