"""The check that tells a taught cause (services/agent_b/taught.py): pure, no Zenoh."""

import math

import msgspec

from aura import reasoning
from aura.common.schemas import CheckAnswer, DialogTurn, LabelModel
from aura.common.taxonomy import Taxonomy, load_taxonomy
from aura.lab.fakes.examples import characterisation_for
from aura.reasoning import label_models
from aura.services.agent_b import taught
from aura.services.agent_b.backend import RulesReasoner
from aura.services.agent_b.dialog import Dialogs, RamSessionStore

TAX = load_taxonomy()
LOST = "ballast_weight_lost"


def lost_model(findings: dict[str, str], cases: int = 2) -> LabelModel:
    return LabelModel(label=LOST, cases=cases, weights={"rising": 2.0, "lift_down": 1.5}, learned=True,
                      findings=findings)


def taught_taxonomy(findings: dict[str, str]) -> tuple[LabelModel, Taxonomy]:
    model = lost_model(findings)
    return model, label_models.with_learned(TAX, [model])


def test_the_check_asked_is_the_one_whose_finding_the_other_leads_do_not_expect() -> None:
    model, tax = taught_taxonomy({"vertical_idle_pwm": "holding_down", "leak_check": "dry",
                                  "depth_surface_reading": "about_zero"})
    belief = reasoning.normalise({"depth_sensor_drift": 0.6, LOST: 0.3, "buoyancy_loss": 0.1})
    assert taught.taught_check(belief, tax, [model], []) == "vertical_idle_pwm"
    # asked already: nothing else its cases found tells it (a normal answer tells nothing of it)
    assert taught.taught_check(belief, tax, [model], ["vertical_idle_pwm"]) is None
    # not among the leads: the catalogue's own choice stands
    behind = reasoning.normalise({"depth_sensor_drift": 0.6, "buoyancy_loss": 0.35, LOST: 0.05})
    assert taught.taught_check(behind, tax, [model], []) is None


def test_a_finding_every_other_lead_expects_as_well_tells_nothing() -> None:
    model, tax = taught_taxonomy({"vertical_idle_pwm": "holding_up"})
    belief = reasoning.normalise({"buoyancy_loss": 0.6, LOST: 0.4})
    assert taught.telling(LOST, belief, tax, model.findings, []) is None
    belief = reasoning.normalise({"depth_sensor_drift": 0.6, LOST: 0.4})
    assert taught.telling(LOST, belief, tax, model.findings, []) == "vertical_idle_pwm"


def test_without_a_finding_yet_a_check_its_cases_never_tried_on_the_anomalys_channels_is_asked() -> None:
    model, tax = taught_taxonomy({"depth_surface_reading": "about_zero", "depth_visual_reference": "consistent"})
    belief = reasoning.normalise({"depth_sensor_drift": 0.55, LOST: 0.45})
    vertical = {"climb": 0.7, "vd": 0.2, "servo6": 0.1}
    # the vertical checks its cases were not asked; the one with the most answers first
    assert taught.taught_check(belief, tax, [model], [], vertical) == "vertical_idle_pwm"
    # once a dialog at most: a check its cases never tried was asked already
    assert taught.taught_check(belief, tax, [model], ["vertical_idle_pwm"], vertical) is None
    # one its cases tried (and found normal) is not tried again: the next
    tried = lost_model({**model.findings, "vertical_idle_pwm": "near_neutral"})
    assert taught.taught_check(belief, tax, [tried], [], vertical) == "leak_check"
    # only where it tells nearly as much as the catalogue's own check
    assert taught.taught_check(belief, tax, [model], [], vertical, catalogue="depth_surface_reading") is None
    # an anomaly on the heading: the checks of the causes that show there
    assert taught.taught_check(belief, tax, [model], [], {"heading": 0.9}) in (
        "compass_vs_visual", "nearby_steel", "motor_test", "esc_beeps", "prop_by_hand")


def test_a_taught_cause_on_a_check_its_cases_never_showed_is_no_likelier_to_give_a_catalogued_finding() -> None:
    _, tax = taught_taxonomy({})
    check = TAX.check("vertical_idle_pwm")
    given = {a: reasoning.likelihood(check, LOST, a, 0.1, tax) for a in check.answers}
    assert math.isclose(sum(given.values()), 1.0)
    assert math.isclose(given["holding_up"], given["holding_down"])
    assert given["near_neutral"] > 0.8
    # unknown keeps the average of the catalogued causes: holding_up, buoyancy_loss's finding, likelier
    unknown = {a: reasoning.likelihood(check, "unknown", a, 0.1, tax) for a in check.answers}
    assert unknown["holding_up"] > unknown["holding_down"]


def test_memory_records_the_normal_answers_too_and_only_a_finding_confirms() -> None:
    examples = [label_models.Example(LOST, {"rising": 0.8}, {"vertical_idle_pwm": "holding_down", "leak_check": "dry"}),
                label_models.Example(LOST, {"rising": 0.7}, {"leak_check": "dry", "motor_test": "all_normal"})]
    (model,) = [m for m in label_models.fit(examples, TAX) if m.label == LOST]
    assert model.findings == {"vertical_idle_pwm": "holding_down", "leak_check": "dry", "motor_test": "all_normal"}
    tax = label_models.with_learned(TAX, [model])
    assert tax.faults[LOST].confirm == ("vertical_idle_pwm",)
    assert LOST not in tax.checks["leak_check"].expect


def test_the_dialog_asks_the_taught_causes_telling_check_and_its_finding_raises_it() -> None:
    def opened(base: str, seed: int = 3) -> tuple[Dialogs, DialogTurn]:
        dialogs = Dialogs(load_taxonomy(), RulesReasoner(), lambda text, k: [], RamSessionStore())
        plain = characterisation_for(base, dialogs.taxonomy, seed=seed)
        taught_cues = {k: v for k, v in reasoning.cues(plain.anomaly).items() if math.isfinite(v)}
        # one case (two that agree would be fitted against the patterns as they stand, and lead the drag outright)
        models = label_models.fit([label_models.Example(LOST, taught_cues, {"vertical_idle_pwm": "holding_down"})],
                                  load_taxonomy())
        return dialogs, dialogs.on_characterisation(msgspec.structs.replace(plain, models=models)).turns[-1]

    def answered(dialogs: Dialogs, turn: DialogTurn, value: str) -> dict[str, float]:
        reply = dialogs.on_operator(DialogTurn(session=turn.session, turn=1, who="operator", kind="answer", text=value,
                                               answer=CheckAnswer(check="vertical_idle_pwm", value=value)))
        return {h.label: h.probability for h in reply.turns[-1].hypotheses}

    dialogs, turn = opened("water_current", seed=4)
    belief = {h.label: h.probability for h in turn.hypotheses}
    # a current leads, the taught cause second: the catalogue would ask the tether's tension (a current against a snag)
    assert sorted(belief, key=lambda k: -belief[k])[:2] == ["water_current", LOST]
    assert reasoning.next_check(belief, dialogs.taxonomy, dialogs.noise)[0] == "tether_tension"
    assert turn.check == "vertical_idle_pwm"
    after = answered(dialogs, turn, "holding_down")
    assert after[LOST] > 0.9 > belief[LOST]
    # the contrary answer (what the other leads expect) lowers it: no case overrides the operator
    dialogs, turn = opened("water_current", seed=4)
    assert answered(dialogs, turn, "near_neutral").get(LOST, 0.0) < belief[LOST]
    # where the catalogue asks nothing (no catalogued cause left to tell from the leader), nothing is asked: the
    # leader is put to the operator, who confirms it or names the cause
    dialogs, turn = opened("depth_sensor_drift")
    assert turn.check is None and LOST in [h.label for h in turn.hypotheses[:2]]
