"""The depths cue: two water-pressure sensors that parted point at the depth sensor, and nothing else does."""

import msgspec
import pytest

from aura import reasoning
from aura.common.schemas import Anomaly, DepthsApart
from aura.common.taxonomy import load_taxonomy
from aura.lab.fakes.samples import build
from aura.reasoning.depths import APART_Z, depths_apart

RHO_G = 9806.65


def _apart(z: float, moved2: float = 0.0) -> DepthsApart:
    return DepthsApart(first_before=147000.0, first_now=147000.0, second_before=147000.0, second_now=147000.0 + moved2,
                       z=z, spread=1170.0, depth_before=4.7, depth_now=4.7, first_per_m=RHO_G, second_per_m=RHO_G,
                       span_m=4.6)


def _depths_event(z: float) -> Anomaly:
    """What the detector raises on ArduSub SITL's drifting baro: the second sensor's share, nothing else moving."""
    return msgspec.structs.replace(build([]), test="depths", md2=z * z, threshold=25.0, dof=1,
                                   contributions={"pressure": 0.0, "pressure2": 1.0}, depths=_apart(z, 1900.0))


@pytest.mark.parametrize(("z", "expected"), [(0.4, 0.0), (-3.4, 0.0), (-4.25, 0.5), (-5.2, 1.0), (7.0, 1.0)])
def test_the_cue_rises_past_what_nominal_running_shows(z: float, expected: float) -> None:
    assert depths_apart(_depths_event(z)) == pytest.approx(expected)
    assert APART_Z[0] > 3.37  # the most ArduSub SITL's nominal dives show (EVALUATION.md)


def test_without_two_water_sensors_the_cue_is_silent() -> None:
    assert reasoning.cues(build([("depth", 5.3, 4.7, 1.0)]))["depths_apart"] == 0.0


def test_parted_sensors_lead_to_the_depth_sensor_and_agreeing_ones_change_nothing() -> None:
    taxonomy = load_taxonomy()
    ranked = reasoning.rank(_depths_event(-5.2), taxonomy)
    assert ranked[0].label == "depth_sensor_drift" and ranked[0].probability > 0.9
    # a buoyancy loss the sensors agree on (ArduSub SITL's: the vertical outputs down, |z| 0.6): ranked as without
    heavier = build([("servo5", 1530.0, 1417.0, 0.5), ("servo6", 1533.0, 1418.0, 0.5)])
    agreed = msgspec.structs.replace(heavier, depths=_apart(0.6))
    assert [(s.label, round(s.probability, 6)) for s in reasoning.rank(agreed, taxonomy)] == \
        [(s.label, round(s.probability, 6)) for s in reasoning.rank(heavier, taxonomy)]


def test_the_facts_say_how_the_sensors_parted() -> None:
    said = reasoning.facts(_depths_event(-5.2))
    assert said[0].startswith("The two water-pressure sensors parted: SCALED_PRESSURE moved +0.0 hPa and "
                              "SCALED_PRESSURE2 +19.0 hPa while the reported depth moved +0.00 m (5.2 standard errors")
    assert not any("water-pressure" in s for s in reasoning.facts(build([("depth", 5.3, 4.7, 1.0)])))
