"""`aura operator` as real processes against a real `aura agent-b` on loopback: a client started after the
session opened shows it whole, and its reply reaches the agent."""

import os
import signal
import socket
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

from aura.common.bus import Inbox, open_bus
from aura.common.config import BusConfig
from aura.common.schemas import Diagnosis, DialogTurn, decode
from aura.common.taxonomy import load_taxonomy
from aura.services.agent_b.examples import characterisation_for

pytestmark = pytest.mark.integration

DEADLINE = 30.0


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_a_late_client_sees_the_whole_session_and_confirms(tmp_path: Path) -> None:
    port = free_port()
    root = f"test{uuid.uuid4().hex[:8]}/aura"
    endpoint = f"tcp/127.0.0.1:{port}"
    env = {**os.environ, "AURA_BUS__ROOT": root, "COLUMNS": "200", "AURA_AGENT_B__PLOTS": "false"}
    env.pop("AURA_CONFIG", None)
    log = (tmp_path / "agent_b.log").open("wb")
    agent = subprocess.Popen([sys.executable, "-m", "aura", "agent-b", "--listen", endpoint,
                              "--state-dir", str(tmp_path / "state")], stdout=log, stderr=subprocess.STDOUT,
                             env=env, start_new_session=True)

    def operator(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run([sys.executable, "-m", "aura", "operator", "--connect", endpoint, *args],
                              capture_output=True, text=True, env=env, timeout=DEADLINE, check=False)

    try:
        with open_bus(BusConfig(connect=[endpoint], root=root), "memory") as bus:
            inbox = Inbox()
            bus.subscribe(bus.keys.dialog_all, inbox, tag="dialog")
            bus.subscribe(bus.keys.diagnosis, inbox, tag="diagnosis")
            end = time.monotonic() + DEADLINE
            while "agent_b" not in bus.alive(timeout=0.5):
                assert agent.poll() is None and time.monotonic() < end, "agent-b did not come up"
            c = characterisation_for("payload_shift", load_taxonomy(), seed=4, primed=True)
            first: DialogTurn | None = None
            while first is None:
                assert time.monotonic() < end, "no agent turn"
                bus.put(bus.keys.characterisation, c)
                message = inbox.get(timeout=0.5)
                if message is not None and message.tag == "dialog":
                    first = decode(message.payload, DialogTurn)

            shown = operator("show", first.session)  # this client starts after the session opened
            assert shown.returncode == 0, shown.stderr
            assert "payload_shift" in shown.stdout and first.check is not None and first.check in shown.stdout

            listed = operator("sessions")
            assert first.session in listed.stdout and "open" in listed.stdout

            sent = operator("send", first.session, "context the vehicle leans to port at rest")
            assert sent.returncode == 0, sent.stderr
            assert "Thank you for the context" in sent.stdout

            # The interactive client, its input piped: it picks the open session, sends, waits for the answer.
            interactive = subprocess.run(
                [sys.executable, "-m", "aura", "operator", "--connect", endpoint],
                input="sessions\nconfirm payload_shift\n",
                capture_output=True, text=True, env=env, timeout=DEADLINE, check=False)
            assert interactive.returncode == 0, interactive.stderr
            assert first.session in interactive.stdout and "conclusion" in interactive.stdout

            diagnosis = None
            while diagnosis is None:
                assert time.monotonic() < end, "no diagnosis"
                message = inbox.get(timeout=0.5)
                if message is not None and message.tag == "diagnosis":
                    diagnosis = decode(message.payload, Diagnosis)
            assert diagnosis.root_cause is not None and diagnosis.root_cause.label == "payload_shift"
            assert diagnosis.turns == 2

            bad = operator("send", first.session, "confirm gremlins")
            assert bad.returncode == 2 and "unknown label" in bad.stderr
    finally:
        os.killpg(agent.pid, signal.SIGTERM)
        try:
            agent.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(agent.pid, signal.SIGKILL)
            agent.wait(timeout=5)
        log.close()
