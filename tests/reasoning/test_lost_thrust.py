"""How much thrust went missing, and whether it is a thruster's to lose (aura.reasoning.lost_thrust)."""

from collections.abc import Callable, Iterable, Mapping

import msgspec
import pytest

from aura import reasoning
from aura.common.schemas import Anomaly, Reading, Telemetry
from aura.common.taxonomy import Taxonomy, load_taxonomy
from aura.common.thruster import table as t200
from aura.lab.fakes.samples import build
from aura.reasoning.clues import WINDOW_CUES, cues
from aura.reasoning.lost_thrust import draw_deficit, moment_fit

FirstRaised = Callable[[str, str, Iterable[int], str], Anomaly]  # the fixture of tests/reasoning/conftest.py
SERVOS = ("servo1", "servo2", "servo3", "servo4", "servo5", "servo6")


def _sample(t: float, values: Mapping[str, float]) -> Telemetry:
    return Telemetry(t=t, values={k: Reading(value=v, msg="X", field=k, unit="") for k, v in values.items()})


def _window(real: Callable[[float], dict[str, float]], twin: Callable[[float], dict[str, float]] | None = None,
            frame: str | None = "vectored") -> Anomaly:
    """Samples every 0.1 s from 2 s before onset to 0.3 s after; `real(s)` and `twin(s)` give each one's values at
    `s` s from onset."""
    base = build([("roll", 0.0, 0.05, 1.0)])
    times = [base.onset_t - 2.0 + 0.1 * i for i in range(24)]
    other = twin or (lambda s: {"roll_rate": 0.0, "pitch_rate": 0.0})
    return msgspec.structs.replace(base, frame=frame,
                                   window_real=[_sample(t, real(t - base.onset_t)) for t in times],
                                   window_twin=[_sample(t, other(t - base.onset_t)) for t in times])


def _descending(efficiency: float, asked: float = 1380.0, idle: float = 1420.0) -> Anomaly:
    """Both vertical outputs at `idle` before onset; from onset thruster 5 is asked `asked` and draws `efficiency` of
    what the T200 table gives for it (the horizontal ones at rest, 0.5 A for the electronics)."""
    draw = t200().current

    def real(s: float) -> dict[str, float]:
        five = asked if s >= 0.0 else idle
        outputs = {n: 1500.0 for n in SERVOS[:4]} | {"servo5": five, "servo6": idle}
        eff = efficiency if s >= 0.0 else 1.0
        current = 0.5 + eff * draw(five) + draw(idle)
        return outputs | {"battery_current": current, "roll_rate": 0.0, "pitch_rate": 0.0}

    return _window(real)


def test_a_dead_thruster_lacks_all_of_its_draw_and_a_weak_one_part() -> None:
    assert draw_deficit(_descending(0.0)) == (pytest.approx(1.0), 0.0)
    assert draw_deficit(_descending(0.5)) == (0.0, pytest.approx(1.0))
    whole, part = draw_deficit(_descending(0.2))  # a thruster at a fifth of its thrust: most of its draw missing
    assert whole == 0.0
    assert part > 0.5
    assert draw_deficit(_descending(0.9)) == (0.0, 0.0)  # a tenth of it missing: within the sensor's reach
    assert draw_deficit(_descending(1.0)) == (0.0, 0.0)  # the current follows the outputs: nothing missing


def test_a_draw_too_small_for_the_sensor_says_nothing() -> None:
    # at a hover's 1530 µs a T200 draws 0.025 A: dead or alive, the current sensor cannot tell
    assert draw_deficit(_descending(0.0, asked=1530.0, idle=1530.0)) == (0.0, 0.0)
    assert draw_deficit(build([("roll", 0.0, 0.05, 1.0)])) == (0.0, 0.0)  # no window


def _rolled(step: float, vertical: float, rate: str = "roll_rate", frame: str | None = "vectored") -> Anomaly:
    """The roll (or pitch) rate steps by `step` rad/s at onset, the vertical outputs held at `vertical` µs."""
    def real(s: float) -> dict[str, float]:
        rates = {"roll_rate": 0.0, "pitch_rate": 0.0} | {rate: step if s >= 0.0 else 0.0}
        return {"servo5": vertical, "servo6": vertical} | rates

    return _window(real, frame=frame)


def test_a_moment_beyond_any_vertical_thrusters_is_no_thrusters() -> None:
    # at idle a vertical thruster gives 0.2 N: a 0.3 rad/s step is a payload's moment, not its loss
    assert moment_fit(_rolled(0.3, 1530.0)) == (0.0, pytest.approx(1.0))
    # in a descent (1420 µs, 3 N a thruster) losing one gives as much
    assert moment_fit(_rolled(0.3, 1420.0)) == (pytest.approx(1.0), 0.0)
    assert moment_fit(_rolled(0.01, 1530.0)) == (0.0, 0.0)  # within a healthy vehicle's rates


def test_a_rate_that_barely_moved_does_not_hide_one_that_stepped() -> None:
    # a dead vertical thruster in a descent rolls the vehicle; its pitch rate wobbles by 0.01 rad/s, which on the
    # BlueROV2 is a larger share of its (smaller) bound than the roll's of its own
    def real(s: float) -> dict[str, float]:
        return {"servo5": 1420.0, "servo6": 1420.0, "roll_rate": 0.12 if s >= 0.0 else 0.0,
                "pitch_rate": 0.012 if s >= 0.0 else 0.0}

    assert moment_fit(_window(real)) == (pytest.approx(1.0), 0.0)


def test_on_the_bluerov2_no_vertical_thruster_pitches_it() -> None:
    # its vertical thrusters sit abeam: a pitch step is beyond them whatever they push; a Heavy's pitch it
    assert moment_fit(_rolled(0.3, 1420.0, "pitch_rate")) == (0.0, pytest.approx(1.0))
    assert moment_fit(_rolled(0.3, 1420.0, "pitch_rate", "vectored_6dof")) == (pytest.approx(1.0), 0.0)
    assert moment_fit(_rolled(0.3, 1420.0, "pitch_rate", None)) == (pytest.approx(1.0), 0.0)


def test_the_cues_carry_them_and_a_stored_case_keeps_them() -> None:
    read = cues(_descending(0.0))
    assert read["draw_all"] == pytest.approx(1.0)
    assert read["draw_part"] == 0.0
    assert cues(_rolled(0.3, 1530.0))["moment_beyond_lift"] == pytest.approx(1.0)
    assert {"draw_all", "draw_part", "moment_within_lift", "moment_beyond_lift"} <= WINDOW_CUES


NEW_CUES = ("draw_all", "draw_part", "moment_within_lift", "moment_beyond_lift")


@pytest.fixture(scope="module")
def vertical_events(first_raised: FirstRaised) -> dict[str, Anomaly]:
    """A dead vertical thruster in a descent and a rolled payload in a hover, each the first residual event of a few
    dives; development seeds."""
    return {"thruster_failure": first_raised("thruster_failure:thruster=5", "descend", range(74002, 74006),
                                             "residual"),
            "payload_shift": first_raised("payload_shift:roll=-20", "hover", range(74011, 74016), "residual")}


@pytest.mark.slow
def test_a_dead_vertical_thruster_in_a_descent_is_no_payload_shift(vertical_events: dict[str, Anomaly]) -> None:
    """Both roll the vehicle with its vertical outputs uneven; the dead thruster's roll is within what its lift could
    give, the payload's beyond what the hover's vertical thrusters give. Without these cues the rules hold a payload
    shift a fair reading of the dead thruster; with them it all but goes, a thruster leads, and the payload shift
    stays one."""
    dead, payload = cues(vertical_events["thruster_failure"]), cues(vertical_events["payload_shift"])
    assert dead["moment_within_lift"] > 0.5 > dead["moment_beyond_lift"]
    assert payload["moment_beyond_lift"] > 0.5 > payload["moment_within_lift"]
    taxonomy = load_taxonomy()
    without = taxonomy.__class__({k: msgspec.structs.replace(f, cues={c: w for c, w in f.cues.items()
                                                                       if c not in NEW_CUES})
                                  for k, f in taxonomy.faults.items()}, taxonomy.checks)

    def payload_shift(event: Anomaly, taxonomy: Taxonomy) -> float:
        return next((h.probability for h in reasoning.rank(event, taxonomy) if h.label == "payload_shift"), 0.0)

    assert payload_shift(vertical_events["thruster_failure"], without) > 0.3 > 0.1 > payload_shift(
        vertical_events["thruster_failure"], taxonomy)
    assert reasoning.rank(vertical_events["thruster_failure"], taxonomy)[0].label.startswith("thruster_")
    assert reasoning.rank(vertical_events["payload_shift"], taxonomy)[0].label == "payload_shift"


def test_a_twin_reanchored_between_level_and_step_steps_of_itself() -> None:
    # set level to the vehicle's 0.2 s before onset, the twin pitches back to its own balance: no moment on the hull
    def real(s: float) -> dict[str, float]:
        return {"servo5": 1530.0, "servo6": 1530.0, "roll_rate": 0.0, "pitch_rate": 0.0}

    def twin(s: float) -> dict[str, float]:
        return real(s) | {"pitch_rate": 0.3 if s >= -0.1 else 0.0}

    reanchored = _window(real, twin, frame="vectored_6dof")
    at = next(i for i, tm in enumerate(reanchored.window_twin) if tm.t >= reanchored.onset_t - 0.25)
    reanchored.window_twin[at] = msgspec.structs.replace(reanchored.window_twin[at], reanchored=True)
    assert moment_fit(reanchored) == (0.0, 0.0)
    # the vehicle's own step reads the moment there
    rolled = _rolled(0.3, 1530.0)
    rolled.window_twin[at] = msgspec.structs.replace(rolled.window_twin[at], reanchored=True)
    assert moment_fit(rolled) == (0.0, pytest.approx(1.0))
    # the same departure in one anchoring is the controller's answer to a moment the twin did not feel
    assert moment_fit(_window(real, twin, frame="vectored_6dof"))[1] == pytest.approx(1.0)
