"""The scripted operator and the CSS rubric of `aura bench paper`."""

import pytest

from aura.common.schemas import DialogTurn, Hypothesis, SuspectedCause
from aura.common.taxonomy import load_taxonomy
from aura.lab.evaluation import MAX_TURNS, ScriptedOperator, css

TAXONOMY = load_taxonomy()


def agent(kind: str, label: str, probability: float, check: str | None) -> DialogTurn:
    return DialogTurn(session="s1", turn=1, who="agent", kind=kind,  # type: ignore[arg-type]
                      hypotheses=[Hypothesis(label=label, probability=probability)], check=check)


def test_operator_answers_the_check_truthfully_before_confirming() -> None:
    operator = ScriptedOperator("thruster_failure", TAXONOMY)
    reply = operator.respond(agent("question", "thruster_failure", 0.5, "motor_test"))
    assert reply is not None and reply.kind == "answer" and reply.answer is not None
    assert reply.session == "s1"
    assert reply.answer.value == TAXONOMY.check("motor_test").expected_answer("thruster_failure") == "one_dead"
    assert "thruster_failure" not in reply.text  # no label named before the confirmation
    reply = operator.respond(agent("question", "thruster_failure", 0.95, "esc_beeps"))
    assert reply is not None and reply.kind == "confirm" and reply.confirm is not None
    assert reply.confirm.label == "thruster_failure" and operator.turns == 2


def test_operator_never_confirms_a_wrong_hypothesis_and_gives_up() -> None:
    operator = ScriptedOperator("tether_snag", TAXONOMY)
    kinds = []
    while (reply := operator.respond(agent("hypotheses", "thruster_failure", 0.99, "motor_test"))) is not None:
        kinds.append(reply.kind)
    assert "confirm" not in kinds and len(kinds) == MAX_TURNS and operator.gave_up
    assert kinds[0] == "answer"


def test_operator_names_a_cause_the_taxonomy_does_not_know() -> None:
    operator = ScriptedOperator("camera_tilt_servo_loose", TAXONOMY, description="the camera tilt servo is loose")
    replies = [operator.respond(agent("question", "payload_shift", 0.4, "still_water_trim")) for _ in range(4)]
    last = replies[-1]
    assert last is not None and last.kind == "confirm" and last.confirm is not None
    assert last.confirm.new and last.confirm.description == "the camera tilt servo is loose"


def test_operator_reports_what_it_finds_where_the_catalogue_cannot_say() -> None:
    findings = {"vertical_idle_pwm": "holding_down"}
    operator = ScriptedOperator("ballast_weight_lost", TAXONOMY, description="a trim weight came off",
                                findings=findings)
    found = operator.respond(agent("question", "buoyancy_loss", 0.6, "vertical_idle_pwm"))
    assert found is not None and found.answer is not None and found.answer.value == "holding_down"
    elsewhere = operator.respond(agent("question", "buoyancy_loss", 0.6, "leak_check"))
    assert elsewhere is not None and elsewhere.answer is not None and elsewhere.answer.value == "dry"


@pytest.mark.parametrize(
    ("suspected", "check", "expected"),
    [
        (None, None, 2),
        (SuspectedCause(label="unknown", confidence=0.3), None, 2),
        (SuspectedCause(label="tether_snag", confidence=0.99), "tether_tension", 1),
        (SuspectedCause(label="thruster_failure", confidence=0.6), None, 3),
        (SuspectedCause(label="thruster_failure", confidence=0.6), "prop_by_hand", 3),  # does not verify it
        (SuspectedCause(label="thruster_failure", confidence=0.6), "motor_test", 4),
        (SuspectedCause(label="thruster_failure", confidence=0.95), "motor_test", 5),
    ],
)
def test_css_rubric(suspected: SuspectedCause | None, check: str | None, expected: int) -> None:
    assert css(suspected, check, "thruster_failure", TAXONOMY) == expected


def test_operator_stays_silent_after_the_agents_conclusion() -> None:
    operator = ScriptedOperator("thruster_failure", TAXONOMY)
    assert operator.respond(agent("conclusion", "thruster_failure", 1.0, None)) is None
    assert operator.turns == 0
