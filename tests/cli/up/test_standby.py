"""Warm spares (aura.standby): a spare imports, waits unpromoted, and starts at once when its service dies."""

import contextlib
import io
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pytest

from aura.common.bus import open_bus
from aura.standby import ENV, Spares, command_of, gate, popen
from aura.up import Supervisor, build_commands


class FakeProc:
    def __init__(self, argv: Sequence[str], standby: bool) -> None:
        self.argv, self.standby = list(argv), standby
        self.pid = id(self)
        self.stdin: io.BytesIO | None = io.BytesIO() if standby else None
        self.code: int | None = None

    def poll(self) -> int | None:
        return self.code

    def wait(self, timeout: float | None = None) -> int:
        return self.code or 0


def test_each_start_after_the_first_is_a_promotion_and_a_new_spare_waits_behind_it() -> None:
    started: list[FakeProc] = []

    def start(argv: Sequence[str], standby: bool) -> Any:
        started.append(FakeProc(argv, standby))
        return started[-1]

    spares = Spares(start)
    argv = ["python", "-m", "aura", "memory", "--connect", "tcp/127.0.0.1:1"]
    first = spares(argv)
    assert [p.standby for p in started] == [False, True] and first is started[0]
    spare = started[1]
    second = spares(argv)  # the service died: its spare takes over
    assert second is spare and spare.stdin is not None and spare.stdin.closed
    assert spares.promoted == 1 and spares.cold == 1 and started[2].standby
    started[2].code = 1  # a spare that died on its own is not promoted: a cold start instead
    third = spares(argv)
    assert third is started[3] and not started[3].standby and spares.cold == 2
    assert command_of(["python", "-m", "aura.up", "router"]) == "router"  # the hub has its spare too
    assert command_of(["python", "-c", "print()"]) is None
    spares(["python", "-c", "print()"])  # no spare for what WARM does not know
    assert not started[-1].standby


def test_the_gate_does_nothing_outside_a_spare_and_waits_for_its_line_in_one(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(ENV, raising=False)
    gate(["agent-a"], io.StringIO(""))  # not a spare: returns at once, whatever stdin holds
    monkeypatch.setenv(ENV, "1")
    gate(["agent-a"], io.StringIO("go\n"))
    assert "aura.services.agent_a.service" in sys.modules and ENV not in os.environ
    monkeypatch.setenv(ENV, "1")
    with pytest.raises(SystemExit) as stopped:
        gate(["agent-a"], io.StringIO(""))  # stdin closed unpromoted: the supervisor is gone
    assert stopped.value.code == 0


@pytest.mark.integration
@pytest.mark.slow
def test_a_killed_service_is_replaced_by_its_spare(tmp_path: Any, free_port: Any, bus_root: str, peer: Any,
                                                    zenoh_session: Any) -> None:
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    env = {**os.environ, "AURA_BUS__ROOT": bus_root}
    env.pop("AURA_CONFIG", None)
    log = (tmp_path / "services.log").open("ab")
    spares = Spares(lambda argv, standby: popen(argv, standby, process_group=0, env=env, stdout=log,
                                                stderr=subprocess.STDOUT))
    commands = build_commands(["agent-a"], connect=[endpoint])
    supervisor = Supervisor(commands, spawn=spares, poll_interval=0.05)
    try:
        with zenoh_session(listen=[endpoint]), open_bus(peer(bus_root, port), "operator") as bus:
            supervisor.step()
            end = time.monotonic() + 60.0
            while "agent_a" not in bus.alive(timeout=0.3) and time.monotonic() < end:
                supervisor.step()
            assert "agent_a" in bus.alive(timeout=1.0)
            spare = spares.spares[tuple(commands["agent-a"])]
            time.sleep(3.0)  # let the spare finish its imports, as it has long done in a running system
            assert spare.poll() is None  # waiting, not serving: only one token
            os.killpg(supervisor.children["agent-a"].pid, signal.SIGKILL)
            killed = time.monotonic()
            while "agent_a" in bus.alive(timeout=0.3):
                supervisor.step()
            while "agent_a" not in bus.alive(timeout=0.3) and time.monotonic() < killed + 30.0:
                supervisor.step()
            back = time.monotonic() - killed
            assert "agent_a" in bus.alive(timeout=1.0)
            assert supervisor.children["agent-a"] is spare and spares.promoted == 1
            assert back < 10.0, back
            print(f"agent_a back {back:.2f} s after SIGKILL, from its spare")
    finally:
        supervisor.stop_all()
        spares.close()
        log.close()


def _children(pid: int) -> list[int]:
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        with contextlib.suppress(OSError):
            fields = stat.read_text().rsplit(")", 1)[1].split()
            if int(fields[1]) == pid and fields[0] != "Z":
                found.append(int(stat.parent.name))
    return found


@pytest.mark.integration
@pytest.mark.slow
def test_aura_up_with_standby_promotes_a_spare_and_leaves_none_behind(
        tmp_path: Path, free_port: Any, bus_root: str, peer: Any, zenoh_session: Any,
        monkeypatch: pytest.MonkeyPatch) -> None:
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    monkeypatch.setenv("AURA_BUS__ROOT", bus_root)
    monkeypatch.delenv("AURA_CONFIG", raising=False)
    commands = build_commands(["agent-a"], connect=[endpoint])
    here = Path(__file__).parent
    with zenoh_session(listen=[endpoint]), open_bus(peer(bus_root, port), "operator") as bus, \
            (tmp_path / "up.log").open("w") as log:
        up = subprocess.Popen([sys.executable, str(here / "stand_in_up.py"), json.dumps(commands), "5", "2",
                               "standby"], stderr=log, process_group=0)
        try:
            end = time.monotonic() + 60.0
            while len(_children(up.pid)) < 2 and time.monotonic() < end:  # the service and its spare
                time.sleep(0.1)
            while "agent_a" not in bus.alive(timeout=0.3) and time.monotonic() < end:
                pass
            first, spare = sorted(_children(up.pid))
            os.killpg(first, signal.SIGKILL)
            # The killed one's token can outlive it for a moment: the token seen must be the spare's, after a gap
            # in which none was, or past Zenoh's 10 s lease if the spare's came before the dead one's went.
            killed, gap_seen = time.monotonic(), False
            while time.monotonic() < end:
                alive = "agent_a" in bus.alive(timeout=0.3)
                gap_seen = gap_seen or not alive
                if first not in _children(up.pid) and alive and (gap_seen or time.monotonic() - killed > 11.0):
                    break
                time.sleep(0.05)
            assert "agent_a" in bus.alive(timeout=1.0) and spare in _children(up.pid)  # the spare serves now
            while len(_children(up.pid)) < 2 and time.monotonic() < end:
                time.sleep(0.05)
            running = _children(up.pid)
            assert len(running) == 2  # the promoted spare, and a new one behind it
            up.send_signal(signal.SIGINT)
            assert up.wait(timeout=30.0) == 0
        finally:
            if up.poll() is None:
                os.killpg(up.pid, signal.SIGKILL)
                up.wait()
    assert not any(Path(f"/proc/{pid}").exists() for pid in running)  # the spare too: none left behind
    assert "started" in (tmp_path / "up.log").read_text()
