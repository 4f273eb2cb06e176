"""Distillation: only confirmed causes become cases, one per session."""

from aura.services.memory.distill import case_from_payload, case_id, distil, verdict


def test_a_confirmed_diagnosis_becomes_a_case_with_its_lesson(make_diagnosis) -> None:
    d = make_diagnosis("tether_snag", "s-7", lesson="The tether was caught on the ladder.")
    case = distil(d)
    assert case is not None
    assert case.id == case_id(d.vehicle, "s-7")
    assert case.payload["label"] == "tether_snag"
    assert case.payload["lesson"] == "The tether was caught on the ladder."
    assert case.payload["first_characterisation"]["text"] == "outputs uneven"
    assert "window_real" not in case.payload["anomaly"]
    assert "ladder" in case.document
    assert case.signature is not None


def test_false_alarms_rejections_and_unknown_causes_are_not_distilled(make_diagnosis) -> None:
    assert verdict(make_diagnosis(false_alarm=True))[0] == "false_alarm"
    assert distil(make_diagnosis(false_alarm=True)) is None
    assert verdict(make_diagnosis(last_word="reject"))[0] == "rejected"
    assert distil(make_diagnosis(last_word="reject")) is None
    assert verdict(make_diagnosis("unknown"))[0] == "unknown_cause"


def test_the_same_session_gives_the_same_case_id(make_diagnosis) -> None:
    a, b = distil(make_diagnosis(session="x", seed=1)), distil(make_diagnosis(session="x", seed=2))
    assert a is not None and b is not None
    assert a.id == b.id
    other = distil(make_diagnosis(session="y"))
    assert other is not None and other.id != a.id


def test_without_a_corrected_characterisation_the_lesson_is_the_cause(make_diagnosis) -> None:
    case = distil(make_diagnosis("payload_shift", lesson=""))
    assert case is not None
    assert case.lesson == "operator confirmed payload_shift"


def test_a_case_rebuilds_from_its_payload(make_diagnosis) -> None:
    case = distil(make_diagnosis("water_current"))
    assert case is not None
    again = case_from_payload(case.payload)
    assert again.signature == case.signature
    assert again.document == case.document


def test_non_finite_numbers_stay_out_of_the_case(make_diagnosis) -> None:
    import json
    import math

    d = make_diagnosis("tether_snag")
    d.anomaly.contributions["servo1"] = math.nan
    d.anomaly.signature[0].observed = math.inf
    case = distil(d)
    assert case is not None
    assert "servo1" not in case.payload["anomaly"]["contributions"]
    assert len(case.payload["anomaly"]["signature"]) == len(d.anomaly.signature) - 1
    json.dumps(case.payload, allow_nan=False)  # a server or an export can carry it


def test_what_the_hold_test_saw_stays_with_the_case(make_diagnosis) -> None:
    import json
    import math

    from aura.common.schemas import Anomaly, HeldVelocity, from_builtins
    from aura.reasoning import cues

    d = make_diagnosis("thruster_degradation")
    moved = {"servo1": 1515.0, "servo2": 1485.0, "servo3": 1485.0, "servo4": 1515.0}
    d.anomaly.held = HeldVelocity(surge_before=0.6, sway_before=0.0, surge_now=0.5, sway_now=0.08,
                                  outputs_before={n: 1500.0 for n in moved} | {"servo5": math.nan},
                                  outputs_now=moved)
    case = distil(d)
    assert case is not None
    json.dumps(case.payload, allow_nan=False)
    stored = from_builtins(case.payload["anomaly"], Anomaly)
    assert stored.held is not None and "servo5" not in stored.held.outputs_before
    # the outputs that moved under held sticks read the same from the case as from the anomaly
    assert cues(stored)["held_outputs"] == cues(d.anomaly)["held_outputs"] == 1.0
    assert cues(stored)["slower"] == cues(d.anomaly)["slower"] > 0.0

    d.anomaly.held = HeldVelocity(surge_before=math.inf, sway_before=0.0, surge_now=0.5, sway_now=0.0)
    case = distil(d)
    assert case is not None and case.payload["anomaly"]["held"] is None


def test_a_case_keeps_the_cues_read_from_its_window(make_diagnosis) -> None:
    import json

    from aura.lab.fakes.samples import TYPICAL, build
    from aura.reasoning import cues
    from aura.reasoning.clues import WINDOW_CUES
    from aura.services.memory.transfer import export_line, read_cases

    anomaly = build(TYPICAL["magnetic_interference"], statustext="EKF3 IMU0 ground mag anomaly, yaw re-aligned")
    case = distil(make_diagnosis("magnetic_interference", anomaly=anomaly))
    assert case is not None
    assert "window_real" not in case.payload["anomaly"]
    kept = case.payload["window_cues"]
    assert set(kept) == WINDOW_CUES and kept["mag_statustext"] == 1.0 == cues(anomaly)["mag_statustext"]
    json.dumps(case.payload, allow_nan=False)
    (again,), problems = read_cases(export_line(case.id, case.payload))  # an export and its import
    assert not problems and again.payload["window_cues"] == kept


def test_an_anomaly_without_a_window_keeps_no_window_cues(make_diagnosis) -> None:
    case = distil(make_diagnosis("tether_snag"))
    assert case is not None and case.payload["window_cues"] is None
