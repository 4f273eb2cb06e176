"""The rules' cues by what they describe, for telling whether a taught cause's cases show the same thing.

Two cases of one cause met in two profiles rarely light the same cue of a kind: a lighter vehicle rises on
``climb_built`` in a hover and on ``climb_stepped`` or ``vertical_rate`` under a pilot's commands; what stays is that
its vertical motion and its lift depart. So a cause's cases are compared on each family's strongest cue (the cues'
own cosine still decides how alike two anomalies are). Measured on the development seasons 5-9 (EVALUATION.md, "A
taught cause on its 2nd encounter, run by run"): the pairs of a lost trim weight's cases agree at 0.47-1.0 by family
and 0.06-1.0 by cue, a reversed thruster's (another thruster each time) at 0.0-0.78 and 0.0-0.77.
"""

from collections.abc import Mapping

FAMILIES: dict[str, tuple[str, ...]] = {
    "yaw": ("heading", "heading_no_rate", "yaw_rate", "yaw_within_thrust", "yaw_resisted", "yaw_driven",
            "heading_off_gyro", "mag_statustext", "field_stepped"),
    "vertical_motion": ("depth", "deeper", "shallower", "vertical_rate", "sinking", "rising", "climb_stepped",
                        "climb_built", "depths_apart"),
    "lift": ("lift_up", "lift_down", "lift_against", "lift_unopposed", "moment_within_lift", "moment_beyond_lift"),
    "attitude": ("attitude",),
    "horizontal_motion": ("horizontal_velocity", "slower", "faster", "moved", "way_slowed", "way_pushed"),
    "outputs": ("servo_horizontal", "servo_vertical", "servo_single", "servo_large", "servo_moderate",
                "servo_vertical_uneven", "servo_vertical_even", "held_outputs"),
    "thrust_line": ("thrust_line", "thrust_beyond"),
    "draw": ("draw_lost", "draw_reduced", "draw_normal", "draw_all", "draw_part"),
}
FAMILY_OF = {cue: family for family, members in FAMILIES.items() for cue in members}


def by_family(found: Mapping[str, float]) -> dict[str, float]:
    """Each family's strongest cue in ``found``; a cue no family lists (one added since) is a family of its own."""
    out: dict[str, float] = {}
    for cue, value in found.items():
        family = FAMILY_OF.get(cue, cue)
        out[family] = max(out.get(family, 0.0), value)
    return out
