"""The shared deterministic reasoning: facts, cues, ranking from the signature and cases, check choice."""

import math
from collections.abc import Callable

import msgspec
import pytest

from aura import reasoning
from aura.common.schemas import Anomaly, CheckAnswer, HeldVelocity, RetrievedCase, SearchHit
from aura.common.taxonomy import UNKNOWN, load_taxonomy
from aura.common.thruster import draw
from aura.lab.fakes.samples import DEG, TYPICAL, build, entry
from aura.reasoning import label_models

MakeAnomaly = Callable[..., Anomaly]

TAXONOMY = load_taxonomy()


def test_the_papers_heading_example_is_transcribed_word_for_word(make_anomaly: MakeAnomaly) -> None:
    anomaly = make_anomaly([("heading", 2 * DEG, 35 * DEG, 0.9), ("servo1", 1500, 1505, 0.1)])
    assert reasoning.facts(anomaly) == ["Observed vehicle heading is 35 degrees, while expected heading is 2 degrees."]


def test_facts_name_the_mavlink_source_and_readable_units(make_anomaly: MakeAnomaly) -> None:
    anomaly = make_anomaly([("depth", 5.0, 5.6, 0.5), ("servo5", 1500, 1580, 0.5)])
    depth, servo = reasoning.facts(anomaly)
    assert depth == ("Observed depth (GLOBAL_POSITION_INT.relative_alt) is 5.60 m, "
                     "while expected depth is 5.00 m.")
    assert "SERVO_OUTPUT_RAW.servo5_raw is 1580 µs" in servo


def test_insignificant_and_non_finite_entries_are_not_stated(make_anomaly: MakeAnomaly) -> None:
    anomaly = make_anomaly([("heading", 2 * DEG, 3 * DEG, 0.0), ("servo2", 1500, 1500, 0.0),
                            ("groundspeed", 0.5, 0.9, 1.0)])
    anomaly.signature[0].observed = math.nan
    assert [f.split(" is ")[0] for f in reasoning.facts(anomaly)] == ["Observed ground speed (VFR_HUD.groundspeed)"]


@pytest.mark.parametrize("label", sorted(TYPICAL))
@pytest.mark.parametrize("with_shares", [True, False])
def test_each_typical_pattern_ranks_its_own_fault_first(label: str, with_shares: bool) -> None:
    ranked = reasoning.rank(build(TYPICAL[label], shares=with_shares), TAXONOMY)
    assert ranked[0].label == label
    assert math.isclose(sum(s.probability for s in ranked), 1.0)
    assert ranked[0].evidence  # it says why
    assert ranked[0].test in TAXONOMY.faults[label].confirm


def test_heading_with_matching_yaw_rate_is_not_the_compass() -> None:
    turned = build([("heading", 2 * DEG, 35 * DEG, 0.4), ("yaw_rate", 0.0, 0.4, 0.4), ("servo3", 1600, 1850, 0.2)])
    jumped = build([("heading", 2 * DEG, 35 * DEG, 0.8), ("yaw_rate", 0.0, 0.01, 0.01)])
    assert reasoning.cues(turned)["heading_no_rate"] < reasoning.cues(jumped)["heading_no_rate"]
    assert reasoning.rank(turned, TAXONOMY)[0].label != "magnetic_interference"
    assert reasoning.rank(jumped, TAXONOMY)[0].label == "magnetic_interference"


def test_the_autopilots_mag_anomaly_text_is_evidence() -> None:
    rows = [("heading", 2 * DEG, 12 * DEG, 0.3), ("yaw_rate", 0.0, 0.1, 0.3), ("servo1", 1500, 1560, 0.4)]
    plain = reasoning.rank(build(rows), TAXONOMY)
    said = reasoning.rank(build(rows, statustext="EKF3 IMU0 ground mag anomaly, yaw re-aligned"), TAXONOMY)
    p = {s.label: s.probability for s in plain}["magnetic_interference"]
    q = {s.label: s.probability for s in said}["magnetic_interference"]
    assert q > p


def test_an_empty_signature_leaves_the_cause_unknown(make_anomaly: MakeAnomaly) -> None:
    ranked = reasoning.rank(make_anomaly([]), TAXONOMY)
    assert ranked[0].label == UNKNOWN


def test_a_relevant_case_lifts_its_label_and_is_cited(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(label_models, "RULED_OUT", (math.inf, math.inf))  # the patterns' veto: test_label_models
    anomaly = build(TYPICAL["water_current"])
    case = RetrievedCase(case_id="case-7", label="tether_snag", score=0.9, lesson="")
    ranked = reasoning.rank(anomaly, TAXONOMY, [case])
    assert ranked[0].label == "tether_snag"
    assert ranked[0].sources[0] == "case-7"
    assert any("case-7" in e for e in ranked[0].evidence)


def test_an_irrelevant_case_changes_nothing() -> None:
    anomaly = build(TYPICAL["water_current"])
    weak = RetrievedCase(case_id="case-8", label="tether_snag", score=0.1)
    assert reasoning.belief_of(reasoning.rank(anomaly, TAXONOMY, [weak])) == reasoning.belief_of(
        reasoning.rank(anomaly, TAXONOMY))


def test_a_case_can_teach_a_label_the_taxonomy_lacks() -> None:
    case = RetrievedCase(case_id="case-9", label="camera_tilt_servo", score=0.95)
    ranked = reasoning.rank(build([("pitch", 0.0, 0.05, 1.0)]), TAXONOMY, [case])
    assert ranked[0].label == "camera_tilt_servo"
    assert ranked[0].test is None


def test_a_case_weighs_only_from_where_its_ramp_starts(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(label_models, "RULED_OUT", (math.inf, math.inf))  # the patterns' veto: test_label_models
    anomaly = build(TYPICAL["water_current"])
    linear = msgspec.structs.replace(reasoning.DEFAULT_WEIGHTS, case_ramp=(0.0, 1.0))
    ramped = msgspec.structs.replace(reasoning.DEFAULT_WEIGHTS, case_ramp=(0.8, 1.0))

    def drag(score: float, weights: reasoning.Weights) -> float:
        case = RetrievedCase(case_id="case-11", label="entanglement_drag", score=score)
        return next(s.score for s in reasoning.rank(anomaly, TAXONOMY, [case], weights=weights)
                    if s.label == "entanglement_drag")

    weight = reasoning.DEFAULT_WEIGHTS.case_weight
    assert drag(0.8, linear) - drag(0.8, ramped) == pytest.approx(weight * 0.8)
    assert drag(0.9, linear) - drag(0.9, ramped) == pytest.approx(weight * 0.4)
    assert drag(1.0, ramped) == pytest.approx(drag(1.0, linear))


def test_a_close_case_of_a_learned_cause_outweighs_the_pattern_it_overruled() -> None:
    anomaly = build(TYPICAL["buoyancy_loss"])
    twin = RetrievedCase(case_id="case-10", label="camera_tube_flooded", score=0.97)
    ranked = reasoning.rank(anomaly, TAXONOMY, [twin])
    assert ranked[0].label == "camera_tube_flooded" and ranked[0].probability > 0.9
    # just past the relevance floor it is cited, but it neither inherits the pattern nor, below its ramp, weighs
    marginal = reasoning.rank(anomaly, TAXONOMY, [msgspec.structs.replace(twin, score=0.62)])
    flooded = next(s for s in marginal if s.label == "camera_tube_flooded")
    assert marginal[0].label == "buoyancy_loss" and flooded.score < 0.5 * marginal[0].score
    assert flooded.sources == ["case-10"] and reasoning.DEFAULT_WEIGHTS.case_ramp[0] > 0.62


def test_cases_of_two_causes_as_near_leave_the_choice_to_the_patterns(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(label_models, "RULED_OUT", (math.inf, math.inf))  # the patterns' veto: test_label_models
    anomaly = build(TYPICAL["thruster_failure"])
    own = RetrievedCase(case_id="case-11", label="thruster_failure", score=0.96)
    other = RetrievedCase(case_id="case-12", label="tether_snag", score=0.93)
    alone = reasoning.rank(anomaly, TAXONOMY, [other])
    both = reasoning.belief_of(reasoning.rank(anomaly, TAXONOMY, [own, other]))
    # alone, the near tether case takes over the pattern; beside the as-near case of the pattern's own
    # cause it cannot tell the two apart, so the pattern's lead stands
    assert alone[0].label == "tether_snag"
    assert both["thruster_failure"] > 0.9 > 0.05 > both["tether_snag"]


def test_a_cause_the_catalogue_cannot_speak_for_answers_like_an_average_cause() -> None:
    check = TAXONOMY.check("tether_tension")
    unknown = {a: reasoning.likelihood(check, UNKNOWN, a, 0.1, TAXONOMY) for a in check.answers}
    assert sum(unknown.values()) == pytest.approx(1.0)
    assert unknown["slack"] > 0.5 > unknown["caught_pulling"]  # most causes leave the tether slack
    assert reasoning.likelihood(check, "tether_snag", "caught_pulling", 0.1, TAXONOMY) > 5 * unknown["caught_pulling"]
    learned = TAXONOMY.with_label("camera_tube_flooded", "water in the camera tube")
    assert reasoning.likelihood(check, "camera_tube_flooded", "slack", 0.1, learned) == pytest.approx(unknown["slack"])
    assert reasoning.likelihood(check, UNKNOWN, "slack", 0.1) == pytest.approx(1 / 3)  # no taxonomy: all alike


def test_a_sign_found_weighs_more_than_one_not_found() -> None:
    tension, camera = TAXONOMY.check("tether_tension"), TAXONOMY.check("tether_camera")
    for check in (tension, camera):  # three answers and two
        for label in ("tether_snag", "water_current", "thruster_failure"):
            total = sum(reasoning.likelihood(check, label, a, 0.1, TAXONOMY) for a in check.answers)
            assert total == pytest.approx(1.0)

    def odds(answer: str, cause: str, other: str) -> float:
        return (reasoning.likelihood(tension, cause, answer, 0.1, TAXONOMY)
                / reasoning.likelihood(tension, other, answer, 0.1, TAXONOMY))

    # a tether found caught and pulling is hard to mistake; one felt slack may still be snagged further down
    found = odds("caught_pulling", "tether_snag", "thruster_failure")
    assert found > 5 * odds("slack", "thruster_failure", "tether_snag")
    # two findings, each the sign of another cause, weigh alike
    assert odds("caught_pulling", "tether_snag", "water_current") == pytest.approx(
        odds("taut_streaming", "water_current", "tether_snag"))


def test_best_check_asks_about_the_catalogued_contenders_before_a_learned_leader() -> None:
    learned = TAXONOMY.with_label("camera_tube_flooded", "water in the camera tube")
    belief = {"camera_tube_flooded": 0.8, "buoyancy_loss": 0.1, "depth_sensor_drift": 0.1}
    check, _ = reasoning.best_check(belief, learned)
    assert check is not None
    expect = learned.check(check).expect
    assert expect.get("buoyancy_loss") != expect.get("depth_sensor_drift")  # it tells those two apart


def test_an_answer_moves_the_belief_by_the_catalogue() -> None:
    anomaly = build(TYPICAL["water_current"])
    before = reasoning.belief_of(reasoning.rank(anomaly, TAXONOMY))
    answer = CheckAnswer(check="tether_tension", value="caught_pulling")
    after = reasoning.belief_of(reasoning.rank(anomaly, TAXONOMY, answers=[answer]))
    assert after["tether_snag"] > before["tether_snag"]
    assert after["water_current"] < before["water_current"]
    off_catalogue = CheckAnswer(check="tether_tension", value="purple")
    assert reasoning.belief_of(reasoning.rank(anomaly, TAXONOMY, answers=[off_catalogue])) == before


def test_best_check_separates_the_leaders() -> None:
    belief = {"water_current": 0.45, "tether_snag": 0.45, UNKNOWN: 0.1}
    check, gain = reasoning.best_check(belief, TAXONOMY)
    assert check == "tether_tension"  # the one check whose answers differ for the two
    assert gain > 0.5
    second, _ = reasoning.best_check(belief, TAXONOMY, asked=["tether_tension"])
    assert second not in (None, "tether_tension")


def test_best_check_with_nothing_left_to_learn() -> None:
    assert reasoning.best_check({"payload_shift": 1.0}, TAXONOMY) == (None, 0.0)


def test_information_gain_is_zero_for_a_check_that_tells_nothing() -> None:
    belief = {"water_current": 0.5, "tether_snag": 0.5}
    assert reasoning.information_gain(belief, TAXONOMY.check("leak_check")) == pytest.approx(0.0, abs=1e-12)


def test_a_stored_case_without_its_window_is_as_similar_as_it_was() -> None:
    said = "EKF3 IMU0 ground mag anomaly, yaw re-aligned"
    live = build(TYPICAL["magnetic_interference"], statustext=said)
    stored = msgspec.structs.replace(build(TYPICAL["magnetic_interference"], statustext=said), window_real=[])
    assert reasoning.similarity(live, stored) == pytest.approx(1.0)
    assert reasoning.similarity(live, live) == pytest.approx(1.0)


def test_a_stored_case_is_compared_on_the_window_cues_it_kept() -> None:
    from aura.common.schemas import to_builtins
    from aura.reasoning.cases import components
    from aura.reasoning.stored_cues import read_window

    said = "EKF3 IMU0 ground mag anomaly, yaw re-aligned"
    live = build(TYPICAL["magnetic_interference"], statustext=said)
    other = build(TYPICAL["magnetic_interference"], statustext=said)  # the same, its STATUSTEXT aside
    stored = msgspec.structs.replace(build(TYPICAL["magnetic_interference"]), window_real=[])
    kept = read_window(other)
    assert kept is not None and kept["mag_statustext"] == 1.0
    quiet = build(TYPICAL["magnetic_interference"], statustext="all well")
    # the query's STATUSTEXT meets the one its case kept, and a query without it no longer looks the same
    assert components(live, stored, kept)[1] == pytest.approx(1.0)
    assert components(quiet, stored, kept)[1] < components(quiet, stored)[1] == pytest.approx(1.0)
    payload = {"label": "magnetic_interference", "anomaly": to_builtins(stored), "window_cues": kept}
    hit = reasoning.case_from_hit(SearchHit(id="c1", score=0.5, payload=payload), quiet)
    old = reasoning.case_from_hit(SearchHit(id="c1", score=0.5, payload={**payload, "window_cues": None}), quiet)
    assert hit is not None and old is not None and hit.score < old.score == pytest.approx(1.0)


def test_hits_from_memory_become_cases() -> None:
    good = SearchHit(id="c1", score=0.8, payload={"label": "payload_shift", "lesson": "ballast moved"})
    nested = SearchHit(id="c2", score=0.7, payload={"root_cause": {"label": "tether_snag"},
                                                    "corrected_characterisation": "snagged"})
    broken = SearchHit(id="c3", score=0.9, payload={"label": "Not A Label!"})
    cases = [reasoning.case_from_hit(h) for h in (good, nested, broken)]
    assert cases[0] == RetrievedCase(case_id="c1", label="payload_shift", score=0.8, lesson="ballast moved")
    assert cases[1] is not None and cases[1].label == "tether_snag" and cases[1].lesson == "snagged"
    assert cases[2] is None


def test_hypotheses_fit_the_dialog_payload() -> None:
    ranked = reasoning.rank(build(TYPICAL["payload_shift"]), TAXONOMY)
    hyps = reasoning.hypotheses(ranked, limit=3)
    assert [h.label for h in hyps] == [s.label for s in ranked[:3]]
    assert all(0.0 <= h.probability <= 1.0 for h in hyps)


def test_every_taxonomy_cue_is_one_the_reasoning_computes() -> None:
    for fault in TAXONOMY.faults.values():
        assert set(fault.cues) <= set(reasoning.CUES), fault.label


def test_similarity_is_high_for_the_same_pattern_and_low_for_another() -> None:
    mag, again = build(TYPICAL["magnetic_interference"]), build(TYPICAL["magnetic_interference"], shares=False)
    buoyancy = build(TYPICAL["buoyancy_loss"])
    assert reasoning.similarity(mag, mag) == pytest.approx(1.0)
    assert reasoning.similarity(mag, again) > 0.8
    assert reasoning.similarity(mag, buoyancy) < reasoning.Weights().min_case_score
    assert reasoning.similarity(mag, build([])) == 0.0


def _slowed(heading_deg: float, speed: float = 0.8, slowed_to: float = 0.6) -> Anomaly:
    """A vehicle in transit slowed along its way (the residual on its north and east velocity) at a heading."""
    c, s = math.cos(heading_deg * DEG), math.sin(heading_deg * DEG)
    return build([("vn", speed * c, slowed_to * c, 0.5 * c * c), ("ve", speed * s, slowed_to * s, 0.5 * s * s),
                  ("heading", heading_deg * DEG, heading_deg * DEG, 0.0), ("groundspeed", speed, slowed_to, 0.5)])


def test_how_alike_two_anomalies_are_does_not_hang_on_where_the_vehicle_pointed() -> None:
    north, east = _slowed(0.0), _slowed(90.0)
    assert set(reasoning.shares(north)) & {"vn", "ve"} == {"vn"} and "ve" in reasoning.shares(east)
    assert reasoning.body_shares(north) == pytest.approx(reasoning.body_shares(east))
    assert reasoning.similarity(north, east) == pytest.approx(1.0)
    # pushed sideways is not slowed along the way, whichever way the vehicle points
    sideways = build([("ve", 0.0, 0.2, 0.5), ("heading", 0.0, 0.0, 0.0), ("groundspeed", 0.8, 0.82, 0.5)])
    assert reasoning.body_shares(sideways)["sway"] > 0.4 > reasoning.body_shares(north)["sway"]
    # the hold test's change is already the body's
    held = msgspec.structs.replace(east, held=HeldVelocity(surge_before=0.8, sway_before=0.0, surge_now=0.6,
                                                           sway_now=0.0), signature=[])
    assert reasoning.body_shares(held)["surge"] == pytest.approx(reasoning.body_shares(north)["surge"])


def test_a_thruster_of_one_layer_is_as_alike_as_another() -> None:
    port, starboard = (build([(servo, 1550.0, 1610.0, 0.9), ("depth", 10.0, 10.05, 0.1)])
                       for servo in ("servo5", "servo6"))
    assert reasoning.compared_shares(port) == pytest.approx(reasoning.compared_shares(starboard))
    assert reasoning.similarity(port, starboard) == pytest.approx(1.0)
    # which output carries the layer still counts: one busy output is not all of them departing alike
    both = build([("servo5", 1550.0, 1580.0, 0.45), ("servo6", 1550.0, 1580.0, 0.45), ("depth", 10.0, 10.05, 0.1)])
    assert reasoning.compared_shares(both)["servo_v2"] == pytest.approx(0.45)
    assert reasoning.similarity(port, both) < 0.9


def test_a_hit_carrying_its_anomaly_is_scored_by_similarity_not_by_memorys_rank() -> None:
    from aura.common.schemas import to_builtins

    stored = to_builtins(build(TYPICAL["magnetic_interference"], anomaly_id="old"))
    hit = SearchHit(id="c1", score=1 / 61, payload={"label": "magnetic_interference", "anomaly": stored})
    near = reasoning.case_from_hit(hit, build(TYPICAL["magnetic_interference"]))
    far = reasoning.case_from_hit(hit, build(TYPICAL["buoyancy_loss"]))
    assert near is not None and far is not None
    assert near.score > 0.9 > reasoning.Weights().min_case_score > far.score
    assert reasoning.case_from_hit(hit) == RetrievedCase(case_id="c1", label="magnetic_interference", score=1 / 61)


def _yaw_kick(kick: float, outputs: tuple[float, float, float, float]) -> Anomaly:
    """A yaw-rate kick, with the heading controller's answer on the horizontal outputs."""
    answer = (-40.0, 40.0, 40.0, -40.0)
    servos = [(f"servo{i}", out, out + d, 0.05) for i, (out, d) in enumerate(zip(outputs, answer, strict=True), 1)]
    return build([("yaw_rate", 0.0, kick, 0.7), ("heading", 0.0, 4 * DEG, 0.1), *servos])


TRANSIT = (1300.0, 1300.0, 1700.0, 1700.0)


@pytest.mark.parametrize(("kick", "outputs", "cue"), [
    (0.2, TRANSIT, 1.0),  # losing one of four thrusters at half output gives about this
    (0.8, TRANSIT, 0.0),  # more than any one thruster's share could take away
    (0.2, (1500.0,) * 4, 0.0),  # hovering: a dead thruster would take nothing away
])
def test_a_yaw_kick_within_a_busy_thrusters_reach_points_at_the_thruster(
        kick: float, outputs: tuple[float, float, float, float], cue: float) -> None:
    anomaly = _yaw_kick(kick, outputs)
    assert reasoning.cues(anomaly)["yaw_within_thrust"] == pytest.approx(cue)
    p = reasoning.belief_of(reasoning.rank(anomaly, TAXONOMY))
    assert (p["thruster_failure"] > p["tether_snag"]) == (cue > 0.5)


def _drawing(anomaly: Anomaly, missing: float) -> Anomaly:
    """The anomaly with the detector's battery-current entry: `missing` A short of what the outputs ask."""
    asked = draw(e.observed for e in anomaly.signature if e.channel.startswith("servo")) + 0.4
    return msgspec.structs.replace(anomaly, signature=[*anomaly.signature, entry("battery_current", asked,
                                                                                 asked - missing)])


def test_the_battery_current_tells_a_dead_thruster_from_a_pull_with_the_same_yaw_kick() -> None:
    kick = _yaw_kick(0.2, TRANSIT)
    one_thruster = draw([kick.signature[2].observed])  # what one of the busy thrusters draws at its output
    assert one_thruster > 2.0
    dead, pulled = _drawing(kick, one_thruster), _drawing(kick, 0.0)
    assert reasoning.cues(dead)["draw_lost"] == 1.0 and reasoning.cues(dead)["draw_normal"] == 0.0
    assert reasoning.cues(pulled)["draw_lost"] == 0.0 and reasoning.cues(pulled)["draw_normal"] == 1.0
    assert reasoning.rank(dead, TAXONOMY)[0].label == "thruster_failure"
    p = reasoning.belief_of(reasoning.rank(pulled, TAXONOMY))
    assert p["tether_snag"] > p["thruster_failure"]
    assert "Observed battery current (SYS_STATUS.current_battery) is" in " ".join(reasoning.facts(dead, limit=20))
    # More missing than any one thruster draws is no dead thruster; half of one is a weak one.
    assert reasoning.cues(_drawing(kick, 3.0 * one_thruster))["draw_lost"] == 0.0
    weak = reasoning.cues(_drawing(kick, 0.5 * one_thruster))
    assert weak["draw_reduced"] > 0.5 > weak["draw_lost"]
    # Idle thrusters draw nothing, dead or alive: a normal draw then clears none of them.
    assert reasoning.cues(_drawing(_yaw_kick(0.2, (1500.0,) * 4), 0.0))["draw_normal"] == 0.0


def test_a_normal_draw_clears_the_horizontal_thrusters_only_where_their_outputs_part() -> None:
    vertical = build([("climb", 0.0, -0.1, 0.5), ("servo5", 1530.0, 1560.0, 0.3), ("servo6", 1530.0, 1555.0, 0.2),
                      *((f"servo{i}", out, out, 0.0) for i, out in enumerate(TRANSIT, 1))])
    assert reasoning.cues(_drawing(vertical, 0.0))["draw_normal"] == 0.0
    # and a normal draw is no part of how alike two anomalies are: it needs busy thrusters, not a fault
    kick = _yaw_kick(0.2, TRANSIT)
    assert reasoning.similarity(_drawing(kick, 0.0), kick) == pytest.approx(1.0)


def _held(outputs_step: float, *, reported: bool = True) -> Anomaly:
    """A hold event: a transit whose speed changed under unchanged sticks, the outputs moving by `outputs_step`."""
    before = {"servo1": 1300.0, "servo2": 1300.0, "servo3": 1700.0, "servo4": 1700.0}
    now = {n: v + outputs_step * sign for (n, v), sign in zip(before.items(), (-1, 1, 1, -1), strict=True)}
    held = HeldVelocity(surge_before=1.2, sway_before=0.0, surge_now=1.15, sway_now=0.15,
                        outputs_before=before if reported else {}, outputs_now=now if reported else {})
    return msgspec.structs.replace(build([("vn", 1.2, 1.15, 0.6), ("ve", 0.0, 0.15, 0.4)]), test="hold", held=held)


def test_outputs_the_twin_does_not_predict_weigh_as_residuals_of_their_own() -> None:
    """A twin driven by the real outputs predicts none of them: the autopilot's answer to a fault it compensates
    (a vertical output 37 µs up against its 2 µs of wander before onset) weighs in the shares the cues read."""
    from aura.common.schemas import Reading, Telemetry

    base = build([("roll", 0.0, 0.05, 1.0)])
    servo = [entry("servo5", 1530.0, 1567.0), entry("servo6", 1531.0, 1535.0)]  # servo6: below the 20 µs floor

    def sample(t: float, value: float | None) -> Telemetry:
        values = {} if value is None else {"servo5": Reading(value=value, msg="SERVO_OUTPUT_RAW", field="servo5_raw",
                                                             unit="us")}
        return Telemetry(t=t, values=values)

    before = [sample(base.onset_t - 3.0 + 0.1 * i, 1528.0 + 4.0 * (i % 2)) for i in range(19)]
    driven = msgspec.structs.replace(base, signature=[*base.signature, *servo], window_real=before,
                                     window_twin=[sample(base.t, None)])
    shares = reasoning.shares(driven)
    assert shares["servo5"] == pytest.approx(18.5**2 / (40.0 + 18.5**2), rel=0.01) and "servo6" not in shares
    assert shares["roll"] + shares["servo5"] == pytest.approx(1.0)
    assert reasoning.cues(driven)["servo_vertical"] > 0.8 > reasoning.cues(base)["servo_vertical"]
    # a twin that predicts the outputs has them in MD² already: nothing is added
    predicted = msgspec.structs.replace(driven, window_twin=[sample(base.t, 1530.0)])
    assert reasoning.shares(predicted) == {"roll": 1.0}


def test_a_small_step_of_quiet_outputs_counts_against_their_own_wander() -> None:
    """ArduSub SITL answers a dead thruster in a held turn with 6 µs on outputs that wandered by 0.3 µs."""
    def quiet(step: float, spread: float) -> Anomaly:
        event = _held(step)
        assert event.held is not None
        held = msgspec.structs.replace(event.held, outputs_spread=dict.fromkeys(event.held.outputs_before, spread))
        return msgspec.structs.replace(event, held=held)

    assert reasoning.cues(_held(6.0))["held_outputs"] == pytest.approx(0.2)  # in µs alone: barely
    assert reasoning.cues(quiet(6.0, 0.3))["held_outputs"] == 1.0
    # never finer than SERVO_OUTPUT_RAW's 1 µs, and a vehicle that wanders as far as it stepped says nothing new
    assert reasoning.cues(quiet(1.5, 0.01))["held_outputs"] == 0.0
    assert reasoning.cues(quiet(6.0, 5.0))["held_outputs"] == pytest.approx(0.2)


def test_outputs_that_move_under_held_sticks_point_at_a_thruster_not_a_current() -> None:
    moved, steady, unreported = _held(15.0), _held(1.0), _held(15.0, reported=False)
    assert reasoning.cues(moved)["held_outputs"] == 1.0
    assert reasoning.cues(steady)["held_outputs"] == 0.0 == reasoning.cues(unreported)["held_outputs"]
    # this vehicle is also pushed across its way, which the fitted weights read as a current: the moved outputs must
    # still take a good part of the belief from the current to a thruster
    def belief(event: Anomaly) -> dict[str, float]:
        return {h.label: h.probability for h in reasoning.rank(event, TAXONOMY)}

    moved_belief, steady_belief = belief(moved), belief(steady)
    thrusters = ("thruster_degradation", "thruster_failure")
    assert sum(moved_belief.get(t, 0.0) for t in thrusters) > 0.25 > 0.01 > sum(steady_belief.get(t, 0.0)
                                                                            for t in thrusters)
    assert steady_belief["water_current"] - moved_belief["water_current"] > 0.25
    assert reasoning.rank(steady, TAXONOMY)[0].label == "water_current"
    # and the rules say so in words
    assert moved.held and steady.held and unreported.held
    assert "; the horizontal thruster outputs moved meanwhile (servo1 -15 µs, servo2 +15 µs" in reasoning.held_fact(
        moved.held)
    assert reasoning.held_fact(steady.held).endswith(", with the horizontal thruster outputs steady.")
    assert reasoning.held_fact(unreported.held).endswith("sway from 0.00 to 0.15 m/s.")


def test_a_confident_cause_is_verified_unless_its_check_tells_too_little() -> None:
    sure = {"entanglement_drag": 0.93, "water_current": 0.04, "tether_snag": 0.03}
    # held CONFIDENT: the operator is asked to confirm it, with the check that would show it (frame fouled),
    # although the tether check would tell a little more
    assert reasoning.best_check(sure, TAXONOMY)[0] == "frame_inspection"
    gains = {c: reasoning.information_gain(sure, TAXONOMY.checks[c], 0.1, TAXONOMY) for c in TAXONOMY.checks}
    assert max(gains, key=lambda c: gains[c]) == "tether_tension"
    # the same for a current, whose own check (drifting) tells little when a tether is the other contender
    current = {"water_current": 0.92, "tether_snag": 0.07, "entanglement_drag": 0.01}
    assert reasoning.best_check(current, TAXONOMY)[0] == "tether_tension"
    # below CONFIDENT the most telling check, as ever
    unsure = {"entanglement_drag": 0.6, "water_current": 0.3, "tether_snag": 0.1}
    assert reasoning.best_check(unsure, TAXONOMY)[0] == "tether_tension"


@pytest.mark.parametrize(("speed", "leader"), [(0.55, "tether_snag"), (0.05, "payload_shift")])
def test_a_pitch_kick_that_also_moves_the_vehicle_is_a_pull_not_a_shifted_weight(speed: float, leader: str) -> None:
    """A tether pulling up and back at the rear pitches the vehicle and drags it off; a shifted weight only tilts it.
    The shares of MD² sit on the pitch either way (the twin's velocities are loose, its attitude tight)."""
    anomaly = build([("pitch_rate", 0.0, -0.7, 0.8), ("pitch", 0.0, -0.2, 0.19),
                     ("groundspeed", 0.01, 0.01 + speed, 0.01)])
    assert reasoning.cues(anomaly)["moved"] == pytest.approx(1.0 if speed > 0.3 else 0.0)
    assert reasoning.rank(anomaly, TAXONOMY)[0].label == leader


@pytest.mark.parametrize(("climb", "leader"), [(-0.12, "buoyancy_loss"), (0.1, "depth_sensor_drift")])
def test_depth_hold_pushing_up_means_a_leak_if_the_vehicle_sinks_and_a_bad_reading_if_it_rises(
        climb: float, leader: str) -> None:
    """Both read deeper than the twin with the vertical outputs pushed up alike; a heavier vehicle sinks while they
    push, one chasing a drifting depth reading rises with them."""
    anomaly = build([("depth", 14.0, 14.15, 0.35), ("servo5", 1530.0, 1462.0, 0.3), ("servo6", 1530.0, 1462.0, 0.1),
                     ("climb", 0.0, climb, 0.25)])
    found = reasoning.cues(anomaly)
    assert (found["sinking"], found["rising"]) == ((1.0, 0.0) if climb < 0 else (0.0, 1.0))
    assert reasoning.rank(anomaly, TAXONOMY)[0].label == leader


def test_a_vehicle_sped_up_under_held_sticks_was_pushed_not_fouled() -> None:
    held = HeldVelocity(surge_before=0.8, sway_before=0.0, surge_now=1.05, sway_now=0.02)
    sped = msgspec.structs.replace(build([("vn", 0.8, 1.05, 0.9), ("ve", 0.0, 0.02, 0.1)]), test="hold", held=held)
    p = reasoning.belief_of(reasoning.rank(sped, TAXONOMY))
    assert reasoning.cues(sped)["faster"] > 0.99
    assert p["water_current"] > p["entanglement_drag"] and p["entanglement_drag"] < 0.05
    # the same change the other way is the slowdown that line on the frame gives
    slowed = msgspec.structs.replace(sped, held=HeldVelocity(surge_before=0.8, sway_before=0.0, surge_now=0.55,
                                                             sway_now=0.02))
    assert reasoning.rank(slowed, TAXONOMY)[0].label == "entanglement_drag"


def _kick_with_answer(kick: float, answer: tuple[float, float, float, float]) -> Anomaly:
    servos = [(f"servo{i}", 1500.0, 1500.0 + d, 0.05) for i, d in enumerate(answer, 1)]
    return build([("yaw_rate", 0.0, kick, 0.7), ("heading", 0.0, 4 * DEG, 0.1), *servos])


def test_the_heading_controllers_answer_tells_an_outside_moment_from_a_compass_error() -> None:
    nose_right = (60.0, -60.0, -60.0, 60.0)  # the frame's yaw pattern: the controller turns the nose right
    resisted = reasoning.cues(_kick_with_answer(-0.3, nose_right))  # yawing left, the controller pushing right
    driven = reasoning.cues(_kick_with_answer(0.3, nose_right))  # yawing right because the controller turns it
    assert (resisted["yaw_resisted"], resisted["yaw_driven"]) == (1.0, 0.0)
    assert (driven["yaw_resisted"], driven["yaw_driven"]) == (0.0, 1.0)
    assert reasoning.rank(_kick_with_answer(0.3, nose_right), TAXONOMY)[0].label == "magnetic_interference"
    assert reasoning.rank(_kick_with_answer(-0.3, nose_right), TAXONOMY)[0].label != "magnetic_interference"
    # one motor set to reverse (MOT_n_DIRECTION): the outputs no longer form the yaw pattern, and nothing is read
    reversed_one = reasoning.cues(_kick_with_answer(-0.3, (-60.0, -60.0, -60.0, 60.0)))
    assert reversed_one["yaw_resisted"] == 0.0 == reversed_one["yaw_driven"]


def test_the_yaw_and_lift_signs_are_the_mixers() -> None:
    from aura.common.channels import HORIZONTAL_YAW, VERTICAL_LIFT
    from aura.common.vehicle.mixer import FRAMES

    for factors in FRAMES.values():
        assert tuple(f[2] for f in factors[:4]) == HORIZONTAL_YAW
        assert {f[3] for f in factors[4:]} == {VERTICAL_LIFT}  # every vertical motor's throttle factor


@pytest.mark.parametrize(("outputs", "up", "down"), [
    ((1470.0, 1468.0), 1.0, 0.0),  # both below neutral against the twin's: more lift, a heavier vehicle
    ((1532.0, 1530.0), 0.0, 1.0),  # both above: pushed down, a lighter one
    ((1470.0, 1530.0), 0.0, 0.0),  # one against the other: a roll held against, no weight change
])
def test_the_vertical_outputs_tell_a_heavier_vehicle_from_a_lighter_one(
        outputs: tuple[float, float], up: float, down: float) -> None:
    anomaly = build([("servo5", 1500.0, outputs[0], 0.3), ("servo6", 1500.0, outputs[1], 0.3),
                     ("climb", 0.0, 0.0, 0.1)])
    found = reasoning.cues(anomaly)
    assert (found["lift_up"], found["lift_down"]) == (up, down)
    p = reasoning.belief_of(reasoning.rank(anomaly, TAXONOMY))
    assert (max(p, key=lambda k: p[k]) == "buoyancy_loss") == (up == 1.0)
