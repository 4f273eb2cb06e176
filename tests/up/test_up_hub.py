"""`aura up`'s own hub: the supervisor starts a real Zenoh router and services that meet there."""

import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from aura.common.bus import open_bus
from aura.common.config import BusConfig
from aura.up import ROUTER, build_commands

HERE = Path(__file__).parent
DEADLINE = 10.0


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port: int = sock.getsockname()[1]
        return port


def wait_for(condition: Callable[[], bool], what: str) -> None:
    end = time.monotonic() + DEADLINE
    while not condition():
        if time.monotonic() > end:
            pytest.fail(f"{what}: not seen before the deadline")


@pytest.mark.integration
def test_services_meet_at_the_hub_and_find_each_other_again_after_it_restarts(tmp_path: Path) -> None:
    hub = f"tcp/127.0.0.1:{free_port()}"
    stand_ins = {"twin": ["twin"], "detector": ["detector"]}
    commands = build_commands(["twin", "detector"], listen=[hub], program=[sys.executable,
                              str(HERE / "stand_in_service.py")], service_commands=stand_ins)
    assert commands[ROUTER][:4] == [sys.executable, "-m", "aura.up", ROUTER]
    log_path = tmp_path / "up.log"
    with log_path.open("w") as log_file:
        up = subprocess.Popen([sys.executable, str(HERE / "stand_in_up.py"), json.dumps(commands), "5"],
                              stderr=log_file, process_group=0)
    try:
        with open_bus(BusConfig(connect=[hub]), "operator") as bus:
            wait_for(lambda: {"twin", "detector"} <= bus.alive(timeout=0.5), "both services' tokens")
            (router_pid,) = re.findall(r"router started \(pid (\d+)\)", log_path.read_text())
            os.kill(int(router_pid), signal.SIGKILL)
            wait_for(lambda: "router exited with signal SIGKILL" in log_path.read_text(), "the router's exit")
            wait_for(lambda: log_path.read_text().count("router started") == 2, "the router's restart")
            # The peers learnt of one another through the hub (gossip), so losing it cut no link.
            assert {"twin", "detector"} <= bus.alive(timeout=0.5)
        # A newcomer finds everyone through the restarted hub.
        with open_bus(BusConfig(connect=[hub]), "agent_a") as late:
            wait_for(lambda: {"twin", "detector", "agent_a"} <= late.alive(timeout=0.5), "tokens via the new hub")
        up.send_signal(signal.SIGINT)
        assert up.wait(timeout=DEADLINE + 5) == 0
    finally:
        if up.poll() is None:
            os.killpg(up.pid, signal.SIGKILL)
            up.wait()
    log = log_path.read_text()
    assert "router stopped" in log
    assert "twin stopped (code 0)" in log
