"""A look that describes a cause the catalogue may lack (services/agent_b/uncatalogued.py): pure, no Zenoh."""

import msgspec

from aura.common.schemas import CheckAnswer, DialogTurn, RetrievedCase
from aura.common.taxonomy import load_taxonomy
from aura.lab.fakes.examples import characterisation_for
from aura.services.agent_b.backend import RulesReasoner
from aura.services.agent_b.dialog import Dialogs, RamSessionStore
from aura.services.agent_b.uncatalogued import describing_check, overturned

TAX = load_taxonomy()
VERTICAL = {"climb": 0.6, "depth": 0.3, "servo5": 0.1}
DRIFT = {"depth_sensor_drift": 0.9, "entanglement_drag": 0.08, "unknown": 0.02}


def test_after_the_first_answer_against_the_lead_a_check_none_of_the_leads_speaks_for_is_asked() -> None:
    against = [("depth_surface_reading", "about_zero")]
    assert overturned("depth_sensor_drift", against, TAX) == [0]
    # the vertical checks of the catalogued causes that show on these channels, the most answers first
    assert describing_check(DRIFT, TAX, against, VERTICAL, catalogue="depth_visual_reference") == "vertical_idle_pwm"
    # no answer yet, or one that bears the lead out: the catalogue's own check stands
    assert describing_check(DRIFT, TAX, [], VERTICAL, catalogue="depth_surface_reading") is None
    assert describing_check(DRIFT, TAX, [("depth_surface_reading", "offset")], VERTICAL, catalogue="x") is None
    # where the catalogue asks nothing (the leader is put to the operator), nothing is asked
    assert describing_check(DRIFT, TAX, against, VERTICAL, catalogue=None) is None


def test_once_a_dialog_and_never_a_check_the_leads_expect_something_of() -> None:
    against = [("depth_surface_reading", "about_zero")]
    # the look was taken: the next answer against the lead asks nothing more
    twice = [*against, ("vertical_idle_pwm", "near_neutral"), ("depth_visual_reference", "consistent")]
    assert describing_check(DRIFT, TAX, twice, VERTICAL, catalogue="thrust_response") is None
    assert describing_check(DRIFT, TAX, [*against, ("vertical_idle_pwm", "near_neutral")], VERTICAL,
                            catalogue="thrust_response") is None
    # a buoyancy loss among the two leads expects the vertical thrusters to hold the vehicle up, yet that check can
    # also show a finding no catalogued cause gives (holding a lighter vehicle down): it describes a new cause still;
    # not the leak check the buoyancy loss expects water on
    heavier = {"depth_sensor_drift": 0.9, "buoyancy_loss": 0.08, "unknown": 0.02}
    assert describing_check(heavier, TAX, against, VERTICAL, catalogue="leak_check") == "vertical_idle_pwm"
    asked = [*against, ("vertical_idle_pwm", "near_neutral")]
    assert describing_check(heavier, TAX, asked, VERTICAL, catalogue="leak_check") is None  # once a dialog
    # memory holds a case this near: the anomaly is one memory has met, not a new cause; the catalogue goes on
    near = RetrievedCase(case_id="c1", label="buoyancy_loss", score=0.9)
    assert describing_check(DRIFT, TAX, against, VERTICAL, catalogue="x", cases=[near]) is None
    far = msgspec.structs.replace(near, score=0.8)
    assert describing_check(DRIFT, TAX, against, VERTICAL, catalogue="x", cases=[far]) == "vertical_idle_pwm"
    # a lead that is a cause the operator taught (no catalogue check of its own) is not the catalogue's to overturn
    assert overturned("ballast_weight_lost", against, TAX) == []


def test_the_dialog_takes_the_look_once_after_the_leads_own_check_came_back_normal() -> None:
    dialogs = Dialogs(load_taxonomy(), RulesReasoner(), lambda text, k: [], RamSessionStore())
    turn = dialogs.on_characterisation(characterisation_for("depth_sensor_drift", dialogs.taxonomy, seed=3)).turns[-1]
    assert turn.hypotheses[0].label == "depth_sensor_drift"
    first = turn.check
    assert first is not None and overturned("depth_sensor_drift", [(first, "about_zero")], TAX) == [0]

    def answer(turn: DialogTurn, check: str, value: str) -> DialogTurn:
        reply = dialogs.on_operator(DialogTurn(session=turn.session, turn=len(asked) + 1, who="operator",
                                               kind="answer", text=value, answer=CheckAnswer(check=check, value=value)))
        asked.append(check)
        return reply.turns[-1]

    asked: list[str] = []
    turn = answer(turn, first, "about_zero")
    assert turn.check == "vertical_idle_pwm"
    turn = answer(turn, "vertical_idle_pwm", "near_neutral")
    assert turn.check not in (None, "vertical_idle_pwm") and turn.check not in asked
