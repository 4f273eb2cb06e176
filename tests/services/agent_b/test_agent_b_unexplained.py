"""A finding the catalogue cannot explain (services/agent_b/unexplained.py): pure, no Zenoh."""

from aura.common.schemas import CheckAnswer, DialogTurn, LabelModel
from aura.common.taxonomy import load_taxonomy
from aura.lab.fakes.examples import characterisation_for
from aura.reasoning import label_models
from aura.services.agent_b.backend import RulesReasoner
from aura.services.agent_b.dialog import Dialogs, RamSessionStore
from aura.services.agent_b.unexplained import unexplained

TAX = load_taxonomy()
TAUGHT = LabelModel(label="thruster_spinning_backwards", cases=1, learned=True, findings={"motor_test": "one_reversed"})


def test_a_finding_no_described_cause_gives_is_unexplained() -> None:
    # the motor test can show a thruster pushing the wrong way round; no catalogued cause expects it
    assert "one_reversed" in TAX.check("motor_test").answers
    assert not any(TAX.check("motor_test").expected_answer(k) == "one_reversed" for k in TAX.faults)
    assert unexplained(("motor_test", "one_reversed"), TAX)
    # a finding a described cause gives, the normal answer, no answer, an answer the check does not have: explained
    assert not unexplained(("motor_test", "one_dead"), TAX)
    assert not unexplained(("motor_test", "all_normal"), TAX)
    assert not unexplained(None, TAX)
    assert not unexplained(("motor_test", "sideways"), TAX)
    assert not unexplained(("no_such_check", "one_reversed"), TAX)
    # a taught cause that expects it does not make it explained by the catalogue
    taught = label_models.with_learned(TAX, [TAUGHT])
    assert taught.check("motor_test").expected_answer("thruster_spinning_backwards") == "one_reversed"
    assert unexplained(("motor_test", "one_reversed"), taught)


def _dialog(answer: str) -> tuple[Dialogs, DialogTurn]:
    dialogs = Dialogs(load_taxonomy(), RulesReasoner(), lambda text, k: [], RamSessionStore())
    turn = dialogs.on_characterisation(characterisation_for("thruster_failure", dialogs.taxonomy, seed=3)).turns[-1]
    assert turn.check == "motor_test"
    reply = dialogs.on_operator(DialogTurn(session=turn.session, turn=1, who="operator", kind="answer", text=answer,
                                           answer=CheckAnswer(check="motor_test", value=answer)))
    return dialogs, reply.turns[-1]


def test_after_an_unexplained_finding_the_leads_go_to_the_operator() -> None:
    _, turn = _dialog("one_reversed")
    assert turn.check is None and turn.kind == "hypotheses"
    # an explained finding: the catalogue goes on asking where it has something to ask
    _, normal = _dialog("all_normal")
    assert normal.check is not None


def test_once_the_operator_rejects_the_leads_the_catalogue_asks_again() -> None:
    dialogs, turn = _dialog("one_reversed")
    reply = dialogs.on_operator(DialogTurn(session=turn.session, turn=2, who="operator", kind="reject",
                                           text="That is not it.")).turns[-1]
    assert reply.check is not None


def test_a_taught_cause_whose_cases_showed_the_finding_rises_and_the_leads_go_to_the_operator() -> None:
    import msgspec

    dialogs = Dialogs(load_taxonomy(), RulesReasoner(), lambda text, k: [], RamSessionStore())
    c = characterisation_for("thruster_failure", dialogs.taxonomy, seed=3)
    turn = dialogs.on_characterisation(msgspec.structs.replace(c, models=[TAUGHT])).turns[-1]
    assert turn.hypotheses[0].label == "thruster_failure"
    before = {h.label: h.probability for h in turn.hypotheses}
    reply = dialogs.on_operator(DialogTurn(session=turn.session, turn=1, who="operator", kind="answer",
                                           text="one_reversed", answer=CheckAnswer(check="motor_test",
                                                                                    value="one_reversed"))).turns[-1]
    assert reply.check is None
    after = {h.label: h.probability for h in reply.hypotheses}
    # the answer its case recorded raises it (as far as the patterns' prior lets it: Bayes, not an override)
    assert after["thruster_spinning_backwards"] > 50 * before["thruster_spinning_backwards"]
    assert after["thruster_spinning_backwards"] > after["thruster_degradation"]


def test_a_check_that_can_show_such_a_finding_describes_a_new_cause_whatever_the_leads_expect() -> None:
    from aura.services.agent_b.uncatalogued import describing_check
    from aura.services.agent_b.unexplained import can_show_unexplained

    assert can_show_unexplained("motor_test", TAX) and can_show_unexplained("vertical_idle_pwm", TAX)
    assert not can_show_unexplained("leak_check", TAX) and not can_show_unexplained("tether_tension", TAX)
    assert not can_show_unexplained("no_such_check", TAX)
    # a payload shift led and the trim came back level: the motor test, though a weak thruster (the second lead)
    # expects one_weak of it, can show a thruster pushing the wrong way round
    leads = {"payload_shift": 0.9, "thruster_degradation": 0.06, "unknown": 0.04}
    horizontal = {"yaw_rate": 0.5, "servo1": 0.3, "roll": 0.2}
    assert describing_check(leads, TAX, [("still_water_trim", "level")], horizontal, catalogue="x") == "motor_test"
