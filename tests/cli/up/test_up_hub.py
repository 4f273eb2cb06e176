"""`aura up`'s own hub: the supervisor starts a real Zenoh router and services that meet there."""

import functools
import os
import re
import signal
import sys
from pathlib import Path
from typing import Any

import pytest

from aura.common.bus import open_bus
from aura.common.config import BusConfig
from aura.up import ROUTER, build_commands

HERE = Path(__file__).parent
DEADLINE = 10.0


@pytest.mark.integration
def test_services_meet_at_the_hub_and_find_each_other_again_after_it_restarts(
    free_port: Any, supervisor: Any, wait_for: Any, longest_stop_s: float,
) -> None:
    wait_for = functools.partial(wait_for, deadline=DEADLINE)
    hub = f"tcp/127.0.0.1:{free_port()}"
    stand_ins = {"twin": ["twin"], "detector": ["detector"]}
    commands = build_commands(["twin", "detector"], listen=[hub], program=[sys.executable,
                              str(HERE / "stand_in_service.py")], service_commands=stand_ins)
    assert commands[ROUTER][:4] == [sys.executable, "-m", "aura.up", ROUTER]
    up, log_path = supervisor(commands)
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
    assert up.wait(timeout=longest_stop_s + 5) == 0
    log = log_path.read_text()
    assert "router stopped" in log
    assert "twin stopped (code 0)" in log
