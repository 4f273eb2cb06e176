"""`aura operator` as real processes against a real `aura agent-b` on loopback: a client started after the
session opened shows it whole, and its reply reaches the agent."""

import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from aura.common.bus import Inbox, open_bus
from aura.common.schemas import Diagnosis, DialogTurn, decode
from aura.common.taxonomy import load_taxonomy
from aura.lab.fakes.examples import characterisation_for

pytestmark = pytest.mark.integration

DEADLINE = 30.0


def test_a_late_client_sees_the_whole_session_and_confirms(
    tmp_path: Path, free_port: Any, bus_root: str, peer: Any, aura: Any, wait_serving: Any,
) -> None:
    port = free_port()
    root = bus_root
    endpoint = f"tcp/127.0.0.1:{port}"
    extra = {"AURA_BUS__ROOT": root, "COLUMNS": "200", "AURA_AGENT_B__PLOTS": "false"}
    env = {**os.environ, **extra}
    env.pop("AURA_CONFIG", None)
    log = tmp_path / "agent_b.log"

    def operator(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run([sys.executable, "-m", "aura", "operator", "--connect", endpoint, *args],
                              capture_output=True, text=True, env=env, timeout=DEADLINE, check=False)

    with aura(["agent-b", "--listen", endpoint, "--state-dir", str(tmp_path / "state")], env=extra, log=log,
              clean=False) as agent, open_bus(peer(root, port), "memory") as bus:
        inbox = Inbox()
        bus.subscribe(bus.keys.dialog_all, inbox, tag="dialog")
        bus.subscribe(bus.keys.diagnosis, inbox, tag="diagnosis")
        end = time.monotonic() + DEADLINE
        wait_serving(bus, agent, log, "agent_b")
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
        # what the agent asked: a check, or (confident from the start) the confirmation itself
        assert "payload_shift" in shown.stdout and (first.check or "confirm payload_shift") in shown.stdout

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
