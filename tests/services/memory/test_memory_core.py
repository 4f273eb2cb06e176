"""Memory's logic against the real qdrant-client in local mode: storing, acknowledging, retrieving."""

import dataclasses
import json
import math
import random
import uuid
from pathlib import Path

import msgspec
import pytest
from qdrant_client import models as qm

from aura.common.schemas import SearchQuery, encode
from aura.lab.fakes import synthetic
from aura.reasoning import label_models
from aura.services.memory.archive import SessionRecord
from aura.services.memory.config import EvidenceWeights, MemorySettings
from aura.services.memory.core import Memory
from aura.services.memory.distill import case_id


def test_a_confirmed_diagnosis_is_stored_archived_and_acknowledged(memory: Memory, make_diagnosis) -> None:
    d = make_diagnosis("tether_snag", "s-1")
    ack = memory.on_diagnosis(d)
    assert ack.stored and ack.error is None
    assert ack.session == "s-1"
    assert ack.case_id == case_id(d.vehicle, "s-1")
    assert memory.store is not None
    assert memory.store.count("cases") == 1
    record = msgspec.json.decode(memory.archive.path("s-1").read_bytes(), type=SessionRecord)
    assert record.status == "distilled"
    assert record.plot_png is None  # drawn after the acknowledgement, beside the record
    assert memory.needs_plot("s-1")
    assert memory.render_plot(d) == "s-1.png"
    assert memory.set_plot("s-1", "s-1.png")
    assert not memory.needs_plot("s-1")
    record = msgspec.json.decode(memory.archive.path("s-1").read_bytes(), type=SessionRecord)
    assert record.plot_png == "s-1.png"
    assert (memory.archive.path("s-1").parent / record.plot_png).read_bytes()[:4] == b"\x89PNG"
    assert record.diagnosis.transcript[-1].kind == "confirm"
    assert record.diagnosis.anomaly.id == d.anomaly.id


def test_the_same_diagnosis_twice_is_one_case(memory: Memory, make_diagnosis) -> None:
    d = make_diagnosis("payload_shift", "s-2")
    first, second = memory.on_diagnosis(d), memory.on_diagnosis(d)
    assert first.stored and second.stored
    assert first.case_id == second.case_id
    assert memory.store is not None and memory.store.count("cases") == 1


def test_false_alarms_and_rejections_are_archived_never_distilled(memory: Memory, make_diagnosis) -> None:
    fa = memory.on_diagnosis(make_diagnosis(session="fa", false_alarm=True))
    rej = memory.on_diagnosis(make_diagnosis(session="rej", last_word="reject"))
    assert fa.stored and fa.case_id is None
    assert rej.stored and rej.case_id is None
    assert memory.store is not None and memory.store.count("cases") == 0
    statuses = {json.loads(p.read_text())["status"] for p in memory.archive.sessions()}
    assert statuses == {"false_alarm", "rejected"}


def test_retrieval_from_the_anomaly_alone_finds_the_right_cause(memory: Memory, make_diagnosis) -> None:
    rng = random.Random(5)
    for label in synthetic.labels():
        for i in range(3):
            assert memory.on_diagnosis(make_diagnosis(label, f"{label}-{i}", seed=rng.randrange(10**6))).stored
    hits_right = 0
    for label in synthetic.labels():
        query = synthetic.anomaly(synthetic.held_out_draw(label, rng), rng)
        result = memory.search("cases", SearchQuery(anomaly=query, k=3))
        assert result.error is None
        assert len(result.hits) == 3
        assert all("signature" in h.payload["evidence"] for h in result.hits)
        hits_right += label in [h.payload["label"] for h in result.hits]
    assert hits_right >= len(synthetic.labels()) - 1


def test_a_new_cause_becomes_a_label_and_is_retrieved(settings: MemorySettings, make_diagnosis) -> None:
    memory = Memory(settings)
    assert memory.open()
    d = make_diagnosis("battery_sag", "s-new", new=True, description="the battery sagged under load",
                       pattern="thruster_degradation", lesson="Voltage sag made every thruster weak.")
    assert memory.on_diagnosis(d).stored
    memory.close()
    labels = json.loads((Path(settings.data_dir) / "labels.json").read_text())
    assert labels["battery_sag"]["description"] == "the battery sagged under load"
    again = Memory(settings)  # a restart keeps the learned label
    assert "battery_sag" in again.labels
    assert again.open()
    result = again.search("cases", SearchQuery(anomaly=d.anomaly, k=1))
    assert result.hits[0].payload["label"] == "battery_sag"
    assert result.hits[0].payload["new_label"] is True
    text = again.search("cases", SearchQuery(text="battery sagged voltage", k=1))
    assert text.hits[0].payload["label"] == "battery_sag"
    again.close()


def test_filters_apply_and_an_unknown_filter_is_a_clear_error(memory: Memory, make_diagnosis) -> None:
    memory.on_diagnosis(make_diagnosis("tether_snag", "a"))
    memory.on_diagnosis(make_diagnosis("water_current", "b"))
    only = memory.search("cases", SearchQuery(text="operator confirmed", k=5, filters={"label": "water_current"}))
    assert [h.payload["label"] for h in only.hits] == ["water_current"]
    bad = memory.search("cases", SearchQuery(text="x", filters={"lesson": "y"}))
    assert bad.hits == [] and bad.error is not None and "cannot filter on lesson" in bad.error


def test_a_locked_store_answers_with_errors_then_recovers(settings: MemorySettings, make_diagnosis) -> None:
    holder = Memory(settings)
    assert holder.open()
    blocked = Memory(settings)
    assert not blocked.open()
    assert blocked.store_error is not None and "held by another process" in blocked.store_error
    result = blocked.search("cases", SearchQuery(text="thruster"))
    assert result.error is not None and "unavailable" in result.error
    ack = blocked.on_diagnosis(make_diagnosis(session="while-locked"))
    assert not ack.stored and ack.error is not None
    assert blocked.archive.path("while-locked").exists()  # the record is kept for the resend
    holder.close()
    assert blocked.open()
    assert blocked.on_diagnosis(make_diagnosis(session="while-locked")).stored
    blocked.close()


def test_a_corrupt_store_is_a_clear_error_and_left_untouched(settings: MemorySettings, make_diagnosis) -> None:
    memory = Memory(settings)
    assert memory.open()
    memory.on_diagnosis(make_diagnosis(session="kept"))
    memory.close()
    meta = Path(settings.data_dir) / "qdrant" / "meta.json"
    meta.write_text("{ not json")
    broken = Memory(settings)
    assert not broken.open()
    assert broken.store_error is not None and "left untouched" in broken.store_error
    assert meta.read_text() == "{ not json"
    assert broken.search("knowledge", SearchQuery(text="compass")).error is not None


def test_a_full_disk_leaves_the_old_record_whole(memory: Memory, make_diagnosis,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    d = make_diagnosis(session="disk", lesson="first")
    assert memory.on_diagnosis(d).stored
    before = memory.archive.path("disk").read_bytes()

    def full(*_args: object) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr("aura.services.memory.archive.os.fsync", full)
    ack = memory.on_diagnosis(make_diagnosis(session="disk", lesson="second"))
    assert not ack.stored
    assert ack.error is not None and "No space left" in ack.error
    assert memory.archive.path("disk").read_bytes() == before
    assert not [p for p in memory.archive.folder.iterdir() if p.name.endswith(".tmp")]


def test_a_missing_collection_is_created_again(memory: Memory, make_diagnosis) -> None:
    assert memory.store is not None
    memory.store.client.delete_collection(memory.settings.cases_collection)
    assert memory.search("cases", SearchQuery(text="thruster")).error is None
    assert memory.on_diagnosis(make_diagnosis(session="after")).stored
    assert memory.store.count("cases") == 1


def test_a_diagnosis_without_its_anomaly_gets_a_negative_ack(memory: Memory) -> None:
    raw = msgspec.msgpack.encode({"schema": "aura.diagnosis/1", "vehicle": "rov2", "t": 1.0, "seq": 1,
                                  "session": "s-broken", "root_cause": {"label": "x", "text": "y"}})
    ack = memory.ack_for_unreadable(raw, "invalid aura.diagnosis/1 payload: missing anomaly")
    assert ack is not None and not ack.stored and ack.session == "s-broken" and ack.vehicle == "rov2"
    assert memory.ack_for_unreadable(b"\xc1garbage", "bad") is None
    assert memory.ack_for_unreadable(encode(SearchQuery(text="x")), "wrong schema") is None


def test_knowledge_is_indexed_when_empty_and_searchable(settings: MemorySettings) -> None:
    memory = Memory(msgspec.structs.replace(settings, auto_index=True))
    assert memory.open()
    assert memory.store is not None and memory.store.count("knowledge") > 0
    result = memory.search("knowledge", SearchQuery(text="ESC beeps missing tone thruster cable", k=2))
    assert result.error is None
    assert result.hits[0].payload["source"].endswith("thruster_failure.md")
    assert any("BR t/13377" in s for s in result.hits[0].payload["sources"])
    memory.close()


def test_a_qdrant_server_that_does_not_answer_is_a_clear_error(settings: MemorySettings, free_port) -> None:
    port = free_port()  # nothing listens here once the socket closes
    memory = Memory(msgspec.structs.replace(settings, url=f"http://127.0.0.1:{port}"))
    assert not memory.open()
    assert memory.store_error is not None and "did not answer" in memory.store_error


def test_qdrant_sparse_vectors_give_the_same_lexical_winner_as_bm25(settings: MemorySettings,
                                                                    make_diagnosis) -> None:
    winners = []
    for lexical in ("bm25", "sparse"):
        memory = Memory(msgspec.structs.replace(settings, lexical=lexical, data_dir=f"{settings.data_dir}-{lexical}"))
        assert memory.open() and memory.store is not None
        assert memory.store.lexical == lexical
        memory.on_diagnosis(make_diagnosis("tether_snag", "a", lesson="The tether caught on the ladder."))
        memory.on_diagnosis(make_diagnosis("payload_shift", "b", lesson="The skid payload slid aft."))
        hits = memory.store.search("cases", text="skid payload", signature=None, k=2, only=("lexical",))
        winners.append(hits[0].payload["label"])
        memory.close()
    assert winners == ["payload_shift", "payload_shift"]


def test_k_hits_offer_k_causes_unless_the_cap_is_lifted(settings: MemorySettings, make_diagnosis) -> None:
    for per_label, expected in ((1, {"tether_snag", "water_current"}), (0, {"tether_snag"})):
        changed = msgspec.structs.replace(settings, per_label=per_label, data_dir=f"{settings.data_dir}-{per_label}")
        memory = Memory(changed)
        assert memory.open()
        for i in range(3):
            memory.on_diagnosis(make_diagnosis("tether_snag", f"t{i}", seed=i))
        memory.on_diagnosis(make_diagnosis("water_current", "w"))
        query = make_diagnosis("tether_snag", "q", seed=7).anomaly
        hits = memory.search("cases", SearchQuery(anomaly=query, k=2)).hits
        assert {h.payload["label"] for h in hits} == expected
        memory.close()


def test_a_plot_path_is_kept_across_a_resend(memory: Memory, make_diagnosis) -> None:
    d = make_diagnosis(session="plotted")
    assert not memory.set_plot("plotted", "plotted.png")  # nothing archived yet
    memory.on_diagnosis(d)
    assert memory.set_plot("plotted", "plotted.png")
    memory.on_diagnosis(d)  # agent_b resent it
    record = memory.archive.read("plotted")
    assert record is not None and record.plot_png == "plotted.png"


def test_a_broken_store_is_tried_again_at_most_once_per_retry_interval(settings: MemorySettings) -> None:
    holder = Memory(settings)
    assert holder.open()
    blocked = Memory(msgspec.structs.replace(settings, retry_s=3600.0))
    first = blocked.search("cases", SearchQuery(text="x"))
    holder.close()
    second = blocked.search("cases", SearchQuery(text="x"))  # free now, but not asked again so soon
    assert first.error is not None and second.error is not None
    assert blocked.open()  # the service's tick asks regardless
    assert blocked.search("cases", SearchQuery(text="x")).error is None
    blocked.close()


def test_each_kind_of_evidence_counts_as_much_as_its_weight(settings: MemorySettings, make_diagnosis) -> None:
    """Numbers that point at one case and words that point at another: the weights decide."""
    from aura.services.memory.signature import signature_of

    numbers = signature_of(make_diagnosis("tether_snag", "q", seed=2).anomaly).vector
    winners = {}
    for name, weights in (("signature", EvidenceWeights(lexical=0.0)), ("lexical", EvidenceWeights(signature=0.0))):
        memory = Memory(msgspec.structs.replace(settings, weights=weights, data_dir=f"{settings.data_dir}-{name}"))
        assert memory.open() and memory.store is not None
        memory.on_diagnosis(make_diagnosis("tether_snag", "t", seed=1))
        memory.on_diagnosis(make_diagnosis("payload_shift", "p", lesson="The skid payload slid aft."))
        hits = memory.store.search("cases", text="skid payload slid", signature=numbers, k=2)
        winners[name] = hits[0].payload["label"]
        assert name in hits[0].payload["evidence"]  # each hit says which evidence ranked it, and where
        memory.close()
    assert winners == {"signature": "tether_snag", "lexical": "payload_shift"}


def test_the_search_reply_carries_what_every_case_taught_and_refits_after_a_new_one(
        memory: Memory, make_diagnosis) -> None:
    first = make_diagnosis("battery_sag", "s-a", new=True, description="the battery sagged", seed=1,
                           pattern="thruster_degradation")
    assert memory.on_diagnosis(first).stored
    query = SearchQuery(anomaly=first.anomaly, k=1)
    models = {m.label: m for m in memory.search("cases", query).models}
    assert models["battery_sag"].learned and models["battery_sag"].cases == 1
    assert memory.search("knowledge", SearchQuery(text="compass")).models == []
    # the same signature confirmed as another cause: both taught, nothing lost
    assert memory.on_diagnosis(make_diagnosis("thruster_degradation", "s-b", anomaly=first.anomaly)).stored
    again = {m.label: m for m in memory.search("cases", query).models}
    assert again["thruster_degradation"].cases == 1 and again["battery_sag"].cases == 1
    assert memory.store is not None and memory.store.count("cases") == 2


def test_a_case_from_an_older_version_teaches_nothing_and_is_kept(memory: Memory, make_diagnosis,
                                                                  caplog: pytest.LogCaptureFixture) -> None:
    assert memory.on_diagnosis(make_diagnosis("water_current", "s-c", seed=2)).stored
    assert memory.store is not None
    old = {"case_id": "old-1", "label": "tether_snag", "lesson": "from an old export", "anomaly": {"id": 1}}
    memory.store.client.upsert(memory.store.collection("cases"), points=[
        qm.PointStruct(id=str(uuid.uuid5(uuid.NAMESPACE_URL, "old-1")), payload=old, vector={})])
    memory.close()  # a restart after `aura memory import` reads every case again
    assert memory.open()
    assert memory.store is not None
    result = memory.search("cases", SearchQuery(text="current", k=5))
    assert result.error is None
    taught = {m.label: m.cases for m in result.models}
    assert taught["water_current"] == 1 and taught.get("tether_snag", 0) == 0  # unreadable: it teaches nothing
    assert "case old-1: its anomaly cannot be read" in caplog.text
    assert memory.store.count("cases") == 2


def test_an_imported_case_with_window_cues_that_are_not_numbers_teaches_the_rest(
        memory: Memory, make_diagnosis, caplog: pytest.LogCaptureFixture) -> None:
    from aura.services.memory.distill import distil

    case = distil(make_diagnosis("battery_sag", "s-w", new=True, description="sagged", pattern="tether_snag"))
    assert case is not None and memory.store is not None
    payload = {**case.payload, "window_cues": {"lift_against": math.inf, "thrust_line": 0.7}}
    memory.store.upsert_cases([dataclasses.replace(case, payload=payload)])  # as `aura memory import` stores it
    memory.close()
    assert memory.open()
    taught = {m.label: m.cases for m in memory.search("cases", SearchQuery(text="sag", k=5)).models}
    assert taught["battery_sag"] == 1
    assert "window_cues['lift_against'] = inf is not a cue in [0, 1], left out" in caplog.text


def test_the_cause_models_read_the_latest_cases_of_each_cause_and_are_fitted_before_the_next_search(
        memory: Memory, make_diagnosis, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(label_models, "PER_CAUSE", 2)
    for i in range(4):
        assert memory.on_diagnosis(make_diagnosis("battery_sag", f"s-{i}", new=True, description="sagged",
                                                  seed=i, pattern="thruster_degradation")).stored
    fitted = memory._models
    assert fitted is not None  # fitted when the case was stored, not left to the next search's deadline
    assert {m.label: m.cases for m in fitted}["battery_sag"] == 2  # 4 stored, the 2 latest taught
    assert memory.search("cases", SearchQuery(text="sagged", k=1)).models == fitted
    assert memory._models is fitted  # the search did not fit again
