"""Whether a thruster pushes against its own output (aura.reasoning.thrust_share)."""

from collections.abc import Callable, Iterable, Mapping

import msgspec
import pytest

from aura import reasoning
from aura.common.schemas import Anomaly, Reading, Telemetry
from aura.common.taxonomy import load_taxonomy
from aura.common.thruster import table as t200
from aura.lab.fakes.samples import build
from aura.reasoning.clues import WINDOW_CUES, cues
from aura.reasoning.thrust_share import attitude_runaway, yaw_beyond_loss

FirstRaised = Callable[[str, str, Iterable[int], str], Anomaly]  # the fixture of tests/reasoning/conftest.py
HORIZONTAL = ("servo1", "servo2", "servo3", "servo4")
RATES = {"roll_rate": 0.0, "pitch_rate": 0.0, "yaw_rate": 0.0, "vn": 0.0, "ve": 0.0, "yaw": 0.0}


def _sample(t: float, values: Mapping[str, float]) -> Telemetry:
    return Telemetry(t=t, values={k: Reading(value=v, msg="X", field=k, unit="") for k, v in values.items()})


def _window(real: Callable[[float], dict[str, float]]) -> Anomaly:
    """Samples every 0.1 s from 2 s before onset to 0.3 s after; `real(s)` gives the vehicle's values `s` s from
    onset, the twin's rates stay at 0."""
    base = build([("roll", 0.0, 0.05, 1.0)])
    times = [base.onset_t - 2.0 + 0.1 * i for i in range(24)]
    return msgspec.structs.replace(base, frame="vectored",
                                   window_real=[_sample(t, real(t - base.onset_t)) for t in times],
                                   window_twin=[_sample(t, RATES) for t in times])


def _rolling(rates: Mapping[float, float], yaw: float = 0.0) -> Anomaly:
    """The roll rate at each of the given seconds from onset (0 before the first), the yaw rate `yaw` from onset."""
    def real(s: float) -> dict[str, float]:
        roll = next((r for at, r in sorted(rates.items(), reverse=True) if s >= at - 1e-9), 0.0)
        return {"servo5": 1530.0, "servo6": 1530.0} | RATES | {"roll_rate": roll, "yaw_rate": yaw if s >= 0.0 else 0.0}

    return _window(real)


def test_a_roll_that_keeps_building_runs_away_and_one_that_is_slowed_does_not() -> None:
    # a vertical thruster pushing the other way: the stabiliser's answer feeds the roll, which builds sample by sample
    assert attitude_runaway(_rolling({0.0: 0.03, 0.1: 0.08, 0.2: 0.15, 0.3: 0.25})) == pytest.approx(1.0)
    # a shifted payload's moment: the rate steps, then the answer slows it
    assert attitude_runaway(_rolling({0.0: 0.15, 0.1: 0.28, 0.2: 0.33, 0.3: 0.33})) == 0.0
    # a rate that barely moved says nothing, however it grows
    assert attitude_runaway(_rolling({0.1: 0.01, 0.2: 0.02, 0.3: 0.035})) == 0.0
    # a roll built with the yaw kicked beside it is a pull off the hull's axis (a tether), no vertical thruster's
    assert attitude_runaway(_rolling({0.0: 0.03, 0.1: 0.08, 0.2: 0.15, 0.3: 0.25}, yaw=0.6)) == 0.0


def test_a_roll_that_stalls_one_sample_still_builds_and_one_that_stepped_and_stopped_does_not() -> None:
    # the rate's samples jitter: a build-up read over two samples keeps going where one sample's growth stalled
    assert attitude_runaway(_rolling({0.0: 0.03, 0.1: 0.10, 0.2: 0.10, 0.3: 0.20})) == pytest.approx(1.0)
    # a shifted payload's roll steps over two samples and then holds: no longer building at the window's end
    assert attitude_runaway(_rolling({0.0: 0.05, 0.1: 0.15, 0.2: 0.25, 0.3: 0.25})) == 0.0


@pytest.mark.parametrize(("frame", "expected"), [("vectored", 0.0), ("vectored_6dof", 1.0)])
def test_a_pitch_that_builds_counts_only_where_the_vertical_thrusters_hold_the_pitch(frame: str,
                                                                                     expected: float) -> None:
    """The BlueROV2's vertical thrusters sit abeam: none holds the pitch, so a pitch moment builds its rate whatever
    the cause; the Heavy's four do."""
    building = {0.0: 0.03, 0.1: 0.08, 0.2: 0.15, 0.3: 0.25}

    def real(s: float) -> dict[str, float]:
        rate = next((r for at, r in sorted(building.items(), reverse=True) if s >= at - 1e-9), 0.0)
        return {"servo5": 1530.0, "servo6": 1530.0} | RATES | {"pitch_rate": rate}

    assert attitude_runaway(msgspec.structs.replace(_window(real), frame=frame)) == pytest.approx(expected)


def _turned(kick: float, level: float = 1700.0, drawn: float = 1.0, answer: float = -50.0,
            pushed: tuple[float, float] = (-0.3, 0.3)) -> Anomaly:
    """The horizontal outputs at `level` before onset; from onset the yaw rate kicks by `kick` rad/s and the vehicle is
    `pushed` (surge, sway; by default along thruster 1's line, as the kick), the heading controller answers with
    `answer` µs of yaw demand on each output (negative: against a positive kick), while the battery draws `drawn` of
    the busiest thruster's table draw and all of the others'."""
    draw = t200().current
    pattern = (1.0, -1.0, -1.0, 1.0)

    def real(s: float) -> dict[str, float]:
        after = s >= 0.0
        outputs = {n: level + (answer * y if after else 0.0) for n, y in zip(HORIZONTAL, pattern, strict=True)}
        drawing = [draw(v) for v in outputs.values()]
        current = 0.5 + sum(drawing) - (1.0 - drawn) * max(drawing) * after
        moved = {"vn": pushed[0], "ve": pushed[1], "yaw_rate": kick} if after else {}
        return outputs | {"servo5": 1500.0, "servo6": 1500.0, "battery_current": current} | RATES | moved

    return _window(real)


def test_a_yaw_kick_beyond_a_lost_thruster_with_its_draw_kept_is_one_pushing_the_other_way() -> None:
    assert yaw_beyond_loss(_turned(1.0)) == pytest.approx(1.0)  # 2 rad/s per unit of output, every amp drawn
    assert yaw_beyond_loss(_turned(0.35)) == 0.0  # within what losing a thruster gives
    assert yaw_beyond_loss(_turned(1.0, drawn=0.0)) == 0.0  # its draw gone: a dead thruster
    assert yaw_beyond_loss(_turned(1.0, answer=50.0)) == 0.0  # the controller drives the yaw: a heading read wrong
    assert yaw_beyond_loss(_turned(1.0, level=1500.0)) == 0.0  # at rest no output works: a pull from outside
    assert yaw_beyond_loss(_turned(1.0, pushed=(-0.05, 0.4))) == 0.0  # pushed abeam, off any thruster's line: a pull
    assert yaw_beyond_loss(build([("roll", 0.0, 0.05, 1.0)])) == 0.0  # no window


def test_one_cue_carries_both_and_a_stored_case_keeps_it() -> None:
    # the same cue for a vertical and a horizontal thruster: the cases of the cause agree whichever thruster it was
    assert cues(_rolling({0.0: 0.03, 0.1: 0.08, 0.2: 0.15, 0.3: 0.25}))["thrust_reversed"] == pytest.approx(1.0)
    assert cues(_turned(1.0))["thrust_reversed"] == pytest.approx(1.0)
    assert cues(_turned(0.35))["thrust_reversed"] == 0.0
    assert "thrust_reversed" in WINDOW_CUES


@pytest.mark.slow
def test_a_reversed_vertical_thruster_is_no_shifted_payload(first_raised: FirstRaised) -> None:
    """Flown: a vertical thruster reversed in transit rolls the vehicle away from its stabiliser, which the rules
    read as a shifted payload without the cue; with it, as no catalogued cause. A shifted payload stays one."""
    reversed_ = first_raised("thruster_reversed:thruster=6", "transit", range(74102, 74105), "residual")
    payload = first_raised("payload_shift:roll=-20", "hover", range(74011, 74016), "residual")
    assert cues(reversed_)["thrust_reversed"] > 0.5
    assert cues(payload)["thrust_reversed"] == 0.0
    taxonomy = load_taxonomy()
    without = taxonomy.__class__({k: msgspec.structs.replace(f, cues={c: w for c, w in f.cues.items()
                                                                       if c != "thrust_reversed"})
                                  for k, f in taxonomy.faults.items()}, taxonomy.checks)
    assert reasoning.rank(reversed_, without)[0].label == "payload_shift"
    assert reasoning.rank(reversed_, taxonomy)[0].label == "unknown"
    assert reasoning.rank(payload, taxonomy)[0].label == "payload_shift"
