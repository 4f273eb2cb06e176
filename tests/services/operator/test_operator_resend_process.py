"""`aura operator send` while the agent is away longer than any fixed wait: the reply is resent until it is
answered, not given up."""

import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from aura.common.bus import Inbox, open_bus
from aura.common.schemas import DialogTurn, decode

pytestmark = [pytest.mark.integration, pytest.mark.slow]
AWAY = 12.0  # s the agent is away: longer than the 10 s the client used to wait


def test_send_resends_until_the_agent_is_back_and_answers(tmp_path: Path, free_port: Any, bus_root: str,
                                                          peer: Any, zenoh_session: Any) -> None:
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    env = {**os.environ, "AURA_BUS__ROOT": bus_root}
    env.pop("AURA_CONFIG", None)
    with zenoh_session(listen=[endpoint]):  # a hub both sides meet at
        client = subprocess.Popen([sys.executable, "-m", "aura", "operator", "--connect", endpoint, "send", "s-away",
                                   "the tether looks taut"], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                  text=True, start_new_session=True)
        try:
            time.sleep(AWAY)  # nobody listens on the operator key: what the client sent so far went nowhere
            assert client.poll() is None, client.communicate()
            with open_bus(peer(bus_root, port), "agent_b") as agent:  # the agent is back
                inbox = Inbox()
                agent.subscribe(agent.keys.dialog_operator_all, inbox, tag="operator")
                message = inbox.get(timeout=10.0)
                assert message is not None, "the client stopped resending"
                turn = decode(message.payload, DialogTurn)
                assert turn.text == "the tether looks taut"
                agent.put(agent.keys.dialog_agent("s-away"), DialogTurn(
                    session="s-away", turn=turn.turn + 1, who="agent", kind="question", text="Is the line slack?"))
                out, err = client.communicate(timeout=20.0)
        finally:
            if client.poll() is None:
                client.kill()
    assert client.returncode == 0, err
    assert "Is the line slack?" in out
