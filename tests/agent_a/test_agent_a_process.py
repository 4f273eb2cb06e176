"""`aura agent-a` as a real process with Zenoh peers on loopback: anomaly in, memory asked, characterisation out."""

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from aura.common.bus import Bus, Inbox, open_bus, reply
from aura.common.config import BusConfig
from aura.common.ollama_server import OllamaServer
from aura.common.schemas import (
    Characterisation,
    DialogTurn,
    SearchHit,
    SearchQuery,
    SearchResult,
    decode,
)
from aura.services.agent_a.samples import DEG, build

pytestmark = pytest.mark.integration

DEADLINE = 30.0  # generous on a shared machine; nothing is asserted about speed
HEADING = [("heading", 2 * DEG, 35 * DEG, 0.8), ("yaw_rate", 0.0, 0.01, 0.01)]


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_for(condition: Callable[[], bool], what: str, every: Callable[[], None] | None = None) -> None:
    end = time.monotonic() + DEADLINE
    while not condition():
        if time.monotonic() > end:
            pytest.fail(f"gave up waiting for {what}")
        if every is not None:
            every()
        time.sleep(0.05)


@contextlib.contextmanager
def agent_a(tmp: Path, port: int, root: str, *args: str) -> Iterator[tuple[subprocess.Popen[bytes], Path]]:
    log_path = tmp / "agent_a.log"
    env = {**os.environ, "AURA_BUS__ROOT": root}
    env.pop("AURA_CONFIG", None)
    with log_path.open("ab") as log:
        proc = subprocess.Popen([sys.executable, "-m", "aura", "agent-a", "--listen", f"tcp/127.0.0.1:{port}",
                                 "--log-level", "DEBUG", *args],
                                stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True)
    try:
        yield proc, log_path
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGTERM)
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(timeout=5)


def wait_alive(bus: Bus, proc: subprocess.Popen[bytes], log: Path) -> None:
    def up() -> bool:
        if proc.poll() is not None:
            pytest.fail(f"agent-a exited with {proc.returncode}:\n{log.read_text()[-3000:]}")
        return "agent_a" in bus.alive(timeout=0.5)

    wait_for(up, "agent_a's liveliness token")


def characterisations(inbox: Inbox, into: list[Characterisation]) -> list[Characterisation]:
    while (m := inbox.get(timeout=0)) is not None:
        if m.tag == "out":
            into.append(decode(m.payload, Characterisation))
    return into


def test_anomaly_to_characterisation_with_memory_and_an_open_session(tmp_path: Path) -> None:
    port, root = free_port(), f"test{uuid.uuid4().hex[:8]}/aura"
    peer = BusConfig(connect=[f"tcp/127.0.0.1:{port}"], root=root)
    queries: list[SearchQuery] = []
    with agent_a(tmp_path, port, root) as (proc, log), open_bus(peer, "memory") as bus:
        inbox = Inbox()
        bus.subscribe(bus.keys.characterisation, inbox, tag="out")
        search = Inbox()
        bus.serve(bus.keys.memory_search, search, tag="search")
        wait_alive(bus, proc, log)
        out: list[Characterisation] = []

        def answer_memory() -> None:
            while (m := search.get(timeout=0)) is not None:
                assert m.query is not None
                queries.append(decode(m.payload, SearchQuery))
                hit = SearchHit(id="case-12", score=0.85, payload={"label": "magnetic_interference", "lesson": "x"})
                reply(m.query, SearchResult(hits=[hit]))

        anomaly = build(HEADING, anomaly_id="a-77")

        def publish() -> None:
            answer_memory()
            if not out:  # repeated until heard: the agent ignores repeats; garbage must not stop it
                bus.session.put(bus.keys.anomaly, b"\x00not msgpack")
                bus.put(bus.keys.anomaly, anomaly)

        wait_for(lambda: bool(characterisations(inbox, out)), "a characterisation", every=publish)
        first = out[0]
        assert first.anomaly.id == "a-77" and queries and queries[0].anomaly is not None
        assert first.suspected is not None and first.suspected.label == "magnetic_interference"
        assert "case-12" in first.text and first.backend == "rules (deterministic)"
        assert first.session is None  # no dialog open yet

        # Agent B opens a session for rov1: later anomalies of rov1 are marked to join it
        turn = DialogTurn(vehicle="rov1", session="rov1-s1", turn=0, who="agent", kind="question")
        n = iter(range(1000))

        def next_anomaly() -> None:
            answer_memory()
            bus.put(bus.keys.dialog_agent("rov1-s1"), turn)
            bus.put(bus.keys.anomaly, build(HEADING, anomaly_id=f"b-{next(n)}"))

        wait_for(lambda: any(c.session == "rov1-s1" for c in characterisations(inbox, out)),
                 "a characterisation that joins the open session", every=next_anomaly)
        time.sleep(0.3)  # let any duplicate arrive before counting
        characterisations(inbox, out)
    ids = [c.anomaly.id for c in out]
    assert len(ids) == len(set(ids)), "one characterisation per anomaly, however often it is heard"
    assert ids.count("a-77") == 1
    assert "ignored a payload" in log.read_text()


def test_llm_slow_and_memory_down_still_give_a_deterministic_answer(tmp_path: Path) -> None:
    port, root = free_port(), f"test{uuid.uuid4().hex[:8]}/aura"
    peer = BusConfig(connect=[f"tcp/127.0.0.1:{port}"], root=root)
    with OllamaServer(mode="slow", delay_s=10.0) as server, \
            agent_a(tmp_path, port, root, "--llm", "ollama", "--ollama-host", server.host, "--timeout", "0.5") \
            as (proc, log), open_bus(peer, "detector") as bus:
        inbox = Inbox()
        bus.subscribe(bus.keys.characterisation, inbox, tag="out")
        wait_alive(bus, proc, log)
        out: list[Characterisation] = []
        anomaly = build(HEADING, anomaly_id="a-78")
        wait_for(lambda: bool(characterisations(inbox, out)), "a characterisation",
                 every=lambda: bus.put(bus.keys.anomaly, anomaly) if not out else None)
        assert server.calls and server.calls[0].model == "gemma3:4b"
    c = out[0]
    assert c.backend == "rules (deterministic, fallback: timeout after 0.5 s)"
    assert c.suspected is None
    assert "memory did not answer" in c.text
    assert c.text.startswith("Observed vehicle heading is 35 degrees, while expected heading is 2 degrees.")
