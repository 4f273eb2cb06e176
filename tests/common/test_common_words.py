"""The words a pilot reads: the shares of MD² in words, one unit per quantity, turns counted as replies, a short
lesson."""

from aura.common import words
from aura.common.schemas import CheckAnswer, Diagnosis, DialogTurn, RootCause
from aura.common.taxonomy import load_taxonomy
from aura.lab.fakes.samples import build


def test_the_shares_say_which_quantity_departs_and_leave_out_the_crumbs() -> None:
    said = words.shares({"vn": 0.9, "ve": 0.08, "yaw": 0.02, "depth": float("nan")})
    assert said == "north speed 90%, east speed 8%"
    assert words.shares({"servo3": 0.01}) == "thruster 3 output 1%"  # the first one is always said
    assert "share" not in said and "vn" not in said


def test_one_unit_per_quantity_whatever_the_mavlink_field_carries() -> None:
    assert words.quantity(35.0, "cm/s") == "0.35 m/s" == words.quantity(0.35, "m/s")
    assert words.quantity(-2500.0, "mm", depth=True) == "2.50 m"  # relative_alt in mm up: a depth in m down
    assert words.quantity(1318.0, "us") == "1318 µs"


def test_turns_are_numbered_as_the_summary_counts_the_pilots_replies() -> None:
    labels = [words.turn_label(who, n, kind) for who, n, kind in
              (("agent", 0, "question"), ("operator", 1, "answer"), ("agent", 2, "question"),
               ("operator", 3, "confirm"), ("agent", 4, "conclusion"))]
    assert labels == ["question 1", "reply 1: answer", "question 2", "reply 2: confirm", "conclusion"]
    assert words.replies(1) == "1 reply from the pilot" and words.replies(2) == "2 replies from the pilot"


def test_the_lesson_is_a_line_saying_what_to_look_for_next_time() -> None:
    anomaly = build([("vn", 0.7, 0.35, 0.92), ("ve", 0.0, 0.16, 0.08)])
    answer = DialogTurn(t=1.0, session="s", turn=1, who="operator", kind="answer",
                        answer=CheckAnswer(check="tether_tension", value="caught_pulling"))
    diagnosis = Diagnosis(session="s", anomaly=anomaly, transcript=[answer], corrected_characterisation="x" * 600,
                          root_cause=RootCause(label="tether_snag", text="t"))
    lesson = words.lesson(diagnosis, load_taxonomy())
    assert lesson == ("when the vehicle departs from its twin in north speed 92%, east speed 8% in STABILIZE, "
                      "think of tether_snag; look first at tether at the surface (tether_tension): it was caught "
                      "pulling")
    assert len(lesson) < 200
