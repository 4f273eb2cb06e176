"""A taught cause's cases compared by what their cues describe: one profile lights one cue of a kind, the next
another."""

from aura.reasoning import CUES, label_models
from aura.reasoning.families import FAMILIES, FAMILY_OF, by_family
from aura.reasoning.label_models import Example


def test_every_cue_of_the_rules_has_one_family_at_most() -> None:
    listed = [c for members in FAMILIES.values() for c in members]
    assert len(listed) == len(set(listed))
    assert set(listed) <= set(CUES)


def test_a_family_shows_its_strongest_cue_and_an_unlisted_cue_stands_alone() -> None:
    found = by_family({"climb_built": 0.9, "vertical_rate": 0.3, "lift_against": 1.0, "a_new_cue": 0.4})
    assert found == {"vertical_motion": 0.9, "lift": 1.0, "a_new_cue": 0.4}
    assert FAMILY_OF["climb_stepped"] == FAMILY_OF["climb_built"]


def test_a_lighter_vehicle_met_in_two_profiles_agrees_on_what_departs() -> None:
    # in a hover it rises on the climb that builds, under the pilot's commands on the vertical rate: no cue in common,
    # the same vertical motion and lift
    hover = Example("ballast_weight_lost", {"climb_built": 1.0, "lift_against": 0.9, "rising": 0.0})
    commanded = Example("ballast_weight_lost", {"vertical_rate": 0.8, "lift_down": 1.0, "climb_built": 0.0})
    assert label_models.agreement([hover, commanded]) >= label_models.AGREE[1]
    # a thruster pushing the wrong way, met once in the yaw and once in the depth: nothing in common
    yawing = Example("thruster_spinning_backwards", {"yaw_rate": 1.0, "servo_single": 0.8})
    sinking = Example("thruster_spinning_backwards", {"sinking": 1.0, "attitude": 0.7})
    assert label_models.agreement([yawing, sinking]) < label_models.AGREE[0]
