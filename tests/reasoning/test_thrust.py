"""A departure along one thruster's line (aura.reasoning.thrust)."""

import math

import msgspec
import pytest

from aura import reasoning
from aura.common.schemas import Anomaly, Reading, Telemetry
from aura.common.taxonomy import load_taxonomy
from aura.common.vehicle.params import load_params
from aura.lab.fakes.samples import build
from aura.reasoning.thrust import HORIZONTAL_AXES, along_thruster, departure, thrust_line

HEADING = 3.0  # rad: the vehicle heads about south, so the body frame is not the north/east one


def _sample(t: float, surge: float, sway: float, rate: float, servo2: float | None = None) -> Telemetry:
    c, s = math.cos(HEADING), math.sin(HEADING)
    values = {"vn": surge * c - sway * s, "ve": surge * s + sway * c, "yaw": HEADING, "yaw_rate": rate}
    if servo2 is not None:
        values["servo2"] = servo2
    return Telemetry(t=t, values={k: Reading(value=v, msg="M", field=k, unit="") for k, v in values.items()})


def _departed(du: float, dv: float, dr: float, servo2: float | None = None) -> Anomaly:
    """The twin goes on at 0.4 m/s ahead; from onset the vehicle departs from it by (du, dv, dr)."""
    base = build([("yaw_rate", 0.0, dr, 0.5), ("ve", 0.0, dv, 0.5)])
    times = [base.onset_t - 2.0 + 0.1 * i for i in range(25)]
    real = [_sample(t, 0.4 + du * (t >= base.onset_t), dv * (t >= base.onset_t), dr * (t >= base.onset_t), servo2)
            for t in times]
    twin = [_sample(t, 0.4, 0.0, 0.0) for t in times]
    return msgspec.structs.replace(base, window_real=real, window_twin=twin)


def test_the_mixers_factors_are_the_thrusters_own_lines() -> None:
    """Each horizontal thruster of the parameter sets pushes along (forward, lateral) and turns the hull by
    p_x F_y - p_y F_x with the signs of its mixing factors; a pull at the tether's point at the rear turns the
    nose away from the side it pulls to."""
    for name in ("bluerov2", "heavy_vonbenzon2022"):
        params = load_params(name)
        for (fwd, lat, yaw), p, d in zip(HORIZONTAL_AXES, params.thruster_position, params.thruster_axis, strict=False):
            moment = p[0] * d[1] - p[1] * d[0]
            assert (math.copysign(1, d[0]), math.copysign(1, d[1]), math.copysign(1, moment)) == (fwd, lat, yaw)
    rear, pull = (-0.2, 0.0), (-0.5, 1.0)  # where the simulator's tether leaves the hull; a pull back and right
    moment = rear[0] * pull[1] - rear[1] * pull[0]
    assert moment < 0.0  # the nose turns left
    assert thrust_line(_departed(0.3 * pull[0], 0.3 * pull[1], math.copysign(0.9, moment)))[0] == 0.0


@pytest.mark.parametrize("thruster", range(4))
def test_each_thrusters_push_either_way_is_its_own(thruster: int) -> None:
    axis = HORIZONTAL_AXES[thruster]
    assert along_thruster(axis) == thruster
    assert along_thruster(tuple(-a for a in axis)) == thruster


def test_the_departure_is_read_in_the_body_frame_since_before_onset() -> None:
    assert departure(_departed(0.3, 0.3, 0.9)) == pytest.approx((0.3, 0.3, 0.9))
    assert departure(build([("vn", 0.4, 0.25, 1.0)])) is None


def test_a_front_thrusters_push_counts_and_a_pull_at_the_rear_does_not() -> None:
    # Thruster 2's push (ArduSub SITL's SIM_ENGINE_MUL=0.5 thruster in a forward transit): ahead, right, nose right.
    assert thrust_line(_departed(0.3, 0.3, 0.9))[0] == 1.0
    assert thrust_line(_departed(-0.3, -0.3, -0.9))[0] == 1.0  # the same line the other way
    # pushed right with the nose turning left: a rear thruster or a tether alike, so silent
    assert thrust_line(_departed(-0.3, 0.3, -0.9)) == (0.0, 0.0)
    # no yaw (a current), or too small to tell from the twin's own error
    assert thrust_line(_departed(0.3, 0.3, 0.0)) == (0.0, 0.0)
    assert thrust_line(_departed(0.04, 0.3, 0.9)) == (0.0, 0.0)
    assert thrust_line(_departed(0.1, 0.3, 0.9))[0] == pytest.approx(0.5)


def test_a_push_the_way_the_output_asks_is_more_than_a_dead_or_weak_thruster_gives() -> None:
    """Thruster 2's positive output pushes back and left and turns the nose left; at 1420 µs it pushes ahead."""
    more = _departed(0.3, 0.3, 0.9, servo2=1420.0)  # ahead, right, nose right: harder than its output asks
    less = _departed(-0.3, -0.3, -0.9, servo2=1420.0)  # its push missing: a dead or weakened thruster
    assert thrust_line(more) == (1.0, 1.0)
    assert thrust_line(less) == (1.0, 0.0)
    assert thrust_line(_departed(-0.3, -0.3, -0.9, servo2=1505.0)) == (1.0, 1.0)  # at rest, yet pushing
    assert thrust_line(_departed(0.3, 0.3, 0.9)) == (1.0, 0.0)  # no output reported: only the line


def test_a_thrusters_line_points_at_the_thruster_not_the_tether() -> None:
    taxonomy = load_taxonomy()
    more, less = _departed(0.3, 0.3, 0.9, servo2=1420.0), _departed(-0.3, -0.3, -0.9, servo2=1420.0)
    plain = msgspec.structs.replace(more, window_real=[], window_twin=[])

    def gap(a: Anomaly, label: str, other: str) -> float:
        scores = {s.label: s.score for s in reasoning.rank(a, taxonomy)}
        return scores[label] - scores[other]

    assert reasoning.cues(more)["thrust_line"] == reasoning.cues(more)["thrust_beyond"] == 1.0
    assert gap(more, "thruster_degradation", "tether_snag") > gap(plain, "thruster_degradation", "tether_snag") + 5.0
    assert gap(less, "thruster_failure", "tether_snag") > gap(plain, "thruster_failure", "tether_snag") + 5.0
    # only a thruster giving other thrust than asked pushes harder than its output asks; a dead one cannot
    assert gap(more, "thruster_degradation", "thruster_failure") > gap(less, "thruster_degradation", "thruster_failure")
    assert {"thrust_line", "thrust_beyond"} <= reasoning.WINDOW_CUES
