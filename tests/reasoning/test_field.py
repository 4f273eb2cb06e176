"""The field cue: a compass whose field's strength stepped points at magnetic interference, and nothing else does."""

import msgspec
import pytest

from aura import reasoning
from aura.common.channels import FIELD_CHANNELS
from aura.common.schemas import Anomaly, FieldStep
from aura.common.taxonomy import load_taxonomy
from aura.lab.fakes.samples import build
from aura.reasoning.field import STEP_Z, field_stepped


def _step(z: float, now: float = 4.61e-5) -> FieldStep:
    return FieldStep(before=4.61e-5, now=now, z=z, spread=1e-7)


def _compass_event(z: float) -> Anomaly:
    """What the detector raises on ArduSub SITL's disturbance in a transit (F5): the field's strength up 92 mG,
    nothing in the twin's residual moving yet."""
    return msgspec.structs.replace(build([]), test="compass", md2=z * z, threshold=64.0, dof=1,
                                   contributions=dict.fromkeys(FIELD_CHANNELS, 1.0 / 3.0),
                                   field=_step(z, 5.53e-5))


@pytest.mark.parametrize(("z", "expected"), [(0.4, 0.0), (-3.9, 0.0), (6.0, 0.5), (-8.0, 1.0), (30.0, 1.0)])
def test_the_cue_rises_to_where_the_test_raises(z: float, expected: float) -> None:
    assert field_stepped(_compass_event(z)) == pytest.approx(expected)


def test_without_the_compass_s_field_the_cue_is_silent() -> None:
    assert reasoning.cues(build([("heading", 1.2, 1.0, 1.0)]))["field_stepped"] == 0.0


def test_a_stepped_field_leads_to_magnetic_interference_and_a_held_one_changes_nothing() -> None:
    taxonomy = load_taxonomy()
    ranked = reasoning.rank(_compass_event(30.0), taxonomy)
    assert ranked[0].label == "magnetic_interference" and ranked[0].probability > 0.9
    # a lost thruster under held sticks: the field held (|z| 0.5), so it ranks as without the reading
    lost = build([("servo1", 1600.0, 1680.0, 0.5), ("yaw_rate", 0.0, 0.1, 0.5)])
    held = msgspec.structs.replace(lost, field=_step(0.5))
    assert [(s.label, round(s.probability, 6)) for s in reasoning.rank(held, taxonomy)] == \
        [(s.label, round(s.probability, 6)) for s in reasoning.rank(lost, taxonomy)]


def test_the_facts_say_how_the_field_stepped() -> None:
    said = reasoning.facts(_compass_event(30.0))
    assert said[0] == ("The strength of the magnetic field the compass reads stepped from 461 to 553 mG (30.0 standard "
                       "errors, 1.0 mG a sample), which turning does not do.")
    assert not any("magnetic field" in s for s in reasoning.facts(msgspec.structs.replace(build([]),
                                                                                            field=_step(0.5))))
    assert STEP_Z[1] == 8.0  # full where the detector raises by default
