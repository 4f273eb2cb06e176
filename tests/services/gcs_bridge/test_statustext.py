"""The bridge's pure part: notices from payloads, MAVLink 2 chunks, the rate limit."""

from aura.common.schemas import Characterisation, Diagnosis, RootCause, SuspectedCause
from aura.lab.fakes.samples import build
from aura.services.gcs_bridge.statustext import INFO, NOTICE, TEXT_BYTES, WARNING, Notice, Notices, Outbox, chunks


def test_a_short_text_is_one_unchunked_message_and_a_long_one_chunks_that_join_back() -> None:
    (one,) = chunks(Notice(WARNING, "AURA: short"), message_id=7)
    assert (one.id, one.seq, one.text) == (0, 0, b"AURA: short")

    text = "AURA: " + "x" * 120
    parts = chunks(Notice(NOTICE, text), message_id=7)
    assert [p.seq for p in parts] == [0, 1, 2] and {p.id for p in parts} == {7}
    assert all(len(p.text) == TEXT_BYTES for p in parts[:-1]) and len(parts[-1].text) < TEXT_BYTES
    assert b"".join(p.text for p in parts).decode() == text


def test_an_exact_multiple_of_50_ends_with_an_empty_chunk_and_unicode_becomes_ascii() -> None:
    parts = chunks(Notice(NOTICE, "y" * 100), message_id=3)
    assert [len(p.text) for p in parts] == [50, 50, 0]
    (one,) = chunks(Notice(NOTICE, "MD² 40 µs"), message_id=3)
    assert one.text == b"MD2 40 us"


def test_a_text_longer_than_four_chunks_is_cut_with_an_ellipsis() -> None:
    parts = chunks(Notice(NOTICE, "z" * 500), message_id=1)
    assert len(parts) == 4 and b"".join(p.text for p in parts).endswith(b"...")


def test_the_outbox_lets_a_burst_out_then_keeps_to_its_rate_in_order_and_drops_nothing() -> None:
    box = Outbox(rate=10.0, burst=3, backlog=100)
    for n in range(6):
        box.add(Notice(INFO, f"n{n}"))
    first = box.take(0.0)
    assert [c.text for c in first] == [b"n0", b"n1", b"n2"]
    assert box.take(0.05) == []  # half a token
    wait = box.wait(0.05)
    assert wait is not None and abs(wait - 0.05) < 1e-9
    assert [c.text for c in box.take(0.1)] == [b"n3"]
    assert [c.text for c in box.take(1.0)] == [b"n4", b"n5"] and box.dropped == 0 and box.wait(1.0) is None


def test_a_full_backlog_drops_the_oldest_and_counts_them() -> None:
    box = Outbox(rate=1.0, burst=1, backlog=2)
    for n in range(4):
        box.add(Notice(INFO, f"n{n}"))
    assert box.dropped == 2 and [c.text for c in box.take(0.0)] == [b"n2"]


def test_each_payload_is_said_once_with_its_severity_and_the_shares_in_words() -> None:
    notices = Notices()
    anomaly = build([("vn", 0.7, 0.4, 0.9), ("ve", 0.0, 0.1, 0.1)], anomaly_id="rov1-a7")
    said = notices.anomaly(anomaly)
    assert said is not None and said.severity == WARNING
    assert "rov1-a7" in said.text and "north speed 90%, east speed 10%" in said.text
    assert notices.anomaly(anomaly) is None  # a republish

    characterisation = Characterisation(anomaly=anomaly, text="t", backend="rules",
                                        suspected=SuspectedCause(label="tether_snag", confidence=0.8),
                                        check="tether_tension")
    said = notices.characterisation(characterisation)
    assert said is not None and said.severity == NOTICE
    assert said.text == "AURA: suspects tether_snag (80%); check tether_tension"

    confirmed = Diagnosis(session="s1", anomaly=anomaly, turns=2,
                          root_cause=RootCause(label="tether_snag", text="the tether caught astern"))
    said = notices.diagnosis(confirmed)
    assert said is not None and said.text == "AURA: confirmed tether_snag after 2 turns: the tether caught astern"
    assert notices.diagnosis(confirmed) is None  # agent_b resends until memory acknowledges
    dismissed = notices.diagnosis(Diagnosis(session="s2", anomaly=anomaly, false_alarm=True))
    assert dismissed is not None and dismissed.severity == INFO and "false alarm" in dismissed.text
