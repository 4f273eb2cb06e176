"""`aura memory` as a real process with a Zenoh peer on loopback: diagnoses acknowledged, searches answered,
bad input answered with errors, and a store locked by another process taken over once it is free."""

import os
import random
import signal
import time
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Any

import msgspec
import pytest

from aura.common.bus import Bus, Inbox, open_bus
from aura.common.schemas import DiagnosisAck, SearchQuery, SearchResult, decode
from aura.lab.fakes import synthetic

pytestmark = pytest.mark.integration

@pytest.fixture
def memory_process(aura: Any) -> Callable[..., Any]:
    """memory_process(data_dir, port, root, log): `aura memory` on that store, listening on the port."""

    def start(data_dir: Path, port: int, root: str, log: Path) -> Any:
        return aura(["memory", "--listen", f"tcp/127.0.0.1:{port}", "--data-dir", str(data_dir), "--log-level",
                     "DEBUG"], env={"AURA_BUS__ROOT": root, "AURA_MEMORY__RETRY_S": "0.3"}, log=log, clean=False)

    return start


@pytest.fixture
def ask(wait_for: Any) -> Callable[[Bus, str, SearchQuery], SearchResult]:
    """ask(bus, key, query): the first answer, asked again until one comes."""

    def first_answer(bus: Bus, key: str, query: SearchQuery) -> SearchResult:
        answers: list[bytes] = []

        def answered() -> bool:
            answers.extend(bus.ask(key, query, timeout=2.0))
            return bool(answers)

        wait_for(answered, f"an answer on {key}")
        return decode(answers[0], SearchResult)

    return first_answer


def test_diagnosis_acknowledged_then_retrieved_and_bad_input_answered(
    tmp_path: Path, make_diagnosis, free_port: Any, bus_root: str, peer: Any, memory_process: Any, ask: Any,
    wait_for: Any, wait_serving: Any,
) -> None:
    port, root, log = free_port(), bus_root, tmp_path / "memory.log"
    with memory_process(tmp_path / "mem", port, root, log) as proc, open_bus(peer(root, port), "agent_b") as bus:
        inbox = Inbox()
        bus.subscribe(bus.keys.diagnosis_ack_all, inbox, tag="ack")
        wait_serving(bus, proc, log, "memory")

        knowledge = ask(bus, bus.keys.knowledge_search, SearchQuery(text="compass calibration near steel", k=2))
        assert knowledge.error is None
        assert knowledge.hits[0].payload["source"].endswith("magnetic_interference.md")

        diagnosis = make_diagnosis("tether_snag", "sess-42")
        acks: list[DiagnosisAck] = []

        def acknowledged() -> bool:
            bus.put(bus.keys.diagnosis, diagnosis)  # agent_b resends until acknowledged
            time.sleep(0.2)
            while (m := inbox.get(timeout=0)) is not None:
                assert m.key == bus.keys.diagnosis_ack("sess-42")
                acks.append(decode(m.payload, DiagnosisAck))
            return bool(acks)

        wait_for(acknowledged, "the diagnosis acknowledgement")
        assert acks[0].stored and acks[0].case_id

        rng = random.Random(9)
        query = synthetic.anomaly(synthetic.held_out_draw("tether_snag", rng), rng)
        cases = ask(bus, bus.keys.memory_search, SearchQuery(anomaly=query, k=1))
        assert cases.error is None
        assert cases.hits[0].payload["session"] == "sess-42"

        replies = list(bus.session.get(bus.keys.memory_search, payload=b"\x93not a query", timeout=5.0))
        assert replies and replies[0].ok is not None
        bad = decode(replies[0].ok.payload.to_bytes(), SearchResult)
        assert bad.error is not None and "malformed query" in bad.error

        broken = msgspec.msgpack.encode({"schema": "aura.diagnosis/1", "session": "sess-broken", "t": 1.0})
        bus.session.put(bus.keys.diagnosis, broken)
        wait_for(lambda: (m := inbox.get(timeout=0.1)) is not None and m.key.endswith("sess-broken")
                 and not decode(m.payload, DiagnosisAck).stored, "a negative ack for the broken diagnosis")

        os.killpg(proc.pid, signal.SIGTERM)
        assert proc.wait(timeout=15) == 0
    assert "ignored a diagnosis" in log.read_text()
    # Drawn off the loop after the ack, and recorded at the latest on the way out.
    sessions = tmp_path / "mem" / "sessions"
    record = msgspec.json.decode((sessions / "sess-42.json").read_bytes())
    assert record["plot_png"] == "sess-42.png"
    assert (sessions / "sess-42.png").read_bytes()[:4] == b"\x89PNG"


def test_a_store_held_by_another_process_is_taken_over_when_free(
    tmp_path: Path, free_port: Any, peer: Any, memory_process: Any, ask: Any, wait_for: Any, wait_serving: Any,
) -> None:
    data = tmp_path / "mem"
    first_port, second_port = free_port(), free_port()
    first_root, second_root = f"a{uuid.uuid4().hex[:8]}/aura", f"b{uuid.uuid4().hex[:8]}/aura"
    with memory_process(data, first_port, first_root, tmp_path / "first.log") as first, \
            open_bus(peer(first_root, first_port), "agent_a") as bus1:
        wait_serving(bus1, first, tmp_path / "first.log", "memory")
        assert ask(bus1, bus1.keys.knowledge_search, SearchQuery(text="leak")).error is None
        with memory_process(data, second_port, second_root, tmp_path / "second.log") as second, \
                open_bus(peer(second_root, second_port), "agent_a") as bus2:
            wait_serving(bus2, second, tmp_path / "second.log", "memory")
            locked = ask(bus2, bus2.keys.knowledge_search, SearchQuery(text="leak"))
            assert locked.error is not None and "held by another process" in locked.error
            os.killpg(first.pid, signal.SIGTERM)
            assert first.wait(timeout=15) == 0

            def served() -> bool:
                return ask(bus2, bus2.keys.knowledge_search, SearchQuery(text="leak")).error is None

            wait_for(served, "the second memory to open the freed store")
