"""A link's first samples carry no state yet: the twin anchors again as soon as the state arrives."""

from aura.common.schemas import Reading, Telemetry
from aura.common.vehicle import load_params
from aura.services.twin.config import TwinSettings
from aura.services.twin.core import Twin


def real(t: float, depth: float | None) -> Telemetry:
    values = {} if depth is None else {
        "depth": Reading(value=depth, msg="GLOBAL_POSITION_INT", field="relative_alt", unit="m"),
    }
    return Telemetry(t=t, mode="ALT_HOLD", armed=True, values=values)


def test_twin_anchors_to_a_state_that_arrives_after_the_first_sample() -> None:
    twin = Twin(load_params("bluerov2"), TwinSettings())
    first = twin.predict(real(0.0, None))
    assert first is not None
    assert first.reanchored
    assert abs(first.get("depth") or 0.0) < 0.01  # nothing to adopt yet
    second = twin.predict(real(0.1, 5.0))
    assert second is not None
    assert second.reanchored
    assert abs((second.get("depth") or 0.0) - 5.0) < 0.01
    later = [twin.predict(real(0.1 * i, 5.0)) for i in range(2, 30)]
    assert not any(s is not None and s.reanchored for s in later)  # once, not a storm
    assert all(s is not None and abs((s.get("depth") or 0.0) - 5.0) < 0.2 for s in later)
