"""The learning loop at Agent A's end, with the real memory service: first a transcription, then, once an
operator-confirmed diagnosis is stored, a characterisation that names the cause and cites the case."""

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

from aura.common.bus import Inbox, open_bus
from aura.common.config import BusConfig
from aura.common.schemas import Anomaly, Characterisation, Diagnosis, DiagnosisAck, RootCause, decode
from aura.services.agent_a.samples import TYPICAL, build

pytestmark = pytest.mark.integration

DEADLINE = 40.0  # generous on a shared machine; nothing is asserted about speed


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
        time.sleep(0.1)


@contextlib.contextmanager
def process(args: list[str], root: str, log_path: Path) -> Iterator[subprocess.Popen[bytes]]:
    env = {**os.environ, "AURA_BUS__ROOT": root}
    env.pop("AURA_CONFIG", None)
    with log_path.open("ab") as log:
        proc = subprocess.Popen([sys.executable, "-m", "aura", *args, "--log-level", "DEBUG"], stdout=log,
                                stderr=subprocess.STDOUT, env=env, start_new_session=True)
    try:
        yield proc
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGTERM)
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(timeout=5)


def test_a_confirmed_case_makes_the_next_characterisation_specific(tmp_path: Path) -> None:
    a_port, m_port, root = free_port(), free_port(), f"test{uuid.uuid4().hex[:8]}/aura"
    peer = BusConfig(connect=[f"tcp/127.0.0.1:{a_port}", f"tcp/127.0.0.1:{m_port}"], root=root)
    agent_args = ["agent-a", "--listen", f"tcp/127.0.0.1:{a_port}", "--connect", f"tcp/127.0.0.1:{m_port}"]
    memory_args = ["memory", "--data-dir", str(tmp_path / "memory"), "--listen", f"tcp/127.0.0.1:{m_port}",
                   "--connect", f"tcp/127.0.0.1:{a_port}"]
    with process(memory_args, root, tmp_path / "memory.log") as memory, \
            process(agent_args, root, tmp_path / "agent_a.log") as agent, open_bus(peer, "agent_b") as bus:
        inbox = Inbox()
        bus.subscribe(bus.keys.characterisation, inbox, tag="out")
        bus.subscribe(bus.keys.diagnosis_ack_all, inbox, tag="ack")

        def up() -> bool:
            for name, proc in (("memory", memory), ("agent_a", agent)):
                if proc.poll() is not None:
                    pytest.fail(f"{name} exited: {(tmp_path / f'{name}.log').read_text()[-3000:]}")
            return {"memory", "agent_a"} <= bus.alive(timeout=0.5)

        wait_for(up, "memory's and agent_a's liveliness tokens")
        got: dict[str, Characterisation] = {}
        acks: list[DiagnosisAck] = []

        def drain() -> None:
            while (m := inbox.get(timeout=0)) is not None:
                if m.tag == "out":
                    c = decode(m.payload, Characterisation)
                    got[c.anomaly.id] = c
                else:
                    acks.append(decode(m.payload, DiagnosisAck))

        def characterised(anomaly: Anomaly) -> Characterisation:
            wait_for(lambda: anomaly.id in got, f"the characterisation of {anomaly.id}",
                     every=lambda: (drain(), None if anomaly.id in got else bus.put(bus.keys.anomaly, anomaly)))
            return got[anomaly.id]

        first = characterised(build(TYPICAL["payload_shift"], anomaly_id="first"))
        assert first.suspected is None and first.retrieved == []

        confirmed = Diagnosis(session="rov1-first", anomaly=first.anomaly, turns=4,
                              root_cause=RootCause(label="payload_shift", text="the skid's ballast slid aft"),
                              corrected_characterisation="Roll offset with uneven vertical outputs: ballast moved.")
        wait_for(lambda: any(a.session == "rov1-first" and a.stored for a in acks), "memory's acknowledgement",
                 every=lambda: (drain(), bus.put(bus.keys.diagnosis, confirmed)))

        second = characterised(build(TYPICAL["payload_shift"], anomaly_id="second", shares=False))
    assert second.retrieved, "memory returned the stored case"
    case = second.retrieved[0]
    assert case.label == "payload_shift" and case.score >= 0.6
    assert second.suspected is not None and second.suspected.label == "payload_shift"
    assert case.case_id in second.text and "previously validated instances" in second.text
    assert second.check == "still_water_trim"
