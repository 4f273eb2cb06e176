"""`aura up`'s supervisor as a real process: a killed child comes back, SIGINT stops everything."""

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

HERE = Path(__file__).parent
DEADLINE = 8.0

# A stand-in service: announces each start with a file named after its pid, stops on SIGINT.
CHILD = """
import pathlib, signal, sys, time
name, folder = sys.argv[1], pathlib.Path(sys.argv[2])
signal.signal(signal.SIGINT, lambda *_: sys.exit(0))
(folder / f"{name}.{__import__('os').getpid()}").touch()
while True:
    time.sleep(1)
"""


def wait_for(condition: Callable[[], bool], what: str) -> None:
    end = time.monotonic() + DEADLINE
    while not condition():
        if time.monotonic() > end:
            pytest.fail(f"{what}: not seen before the deadline")
        time.sleep(0.05)


def pids(folder: Path, name: str) -> list[int]:
    return sorted(int(p.suffix[1:]) for p in folder.glob(f"{name}.*"))


def gone(pid: int) -> bool:
    """No such process, or only its zombie left for whoever reaps it."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:
        return True
    return stat.rsplit(")", 1)[1].split()[0] == "Z"


def start_up(tmp_path: Path, names: tuple[str, ...]) -> tuple[subprocess.Popen[bytes], Path]:
    commands = {name: [sys.executable, "-c", CHILD, name, str(tmp_path)] for name in names}
    log_path = tmp_path / "up.log"
    with log_path.open("w") as log_file:
        up = subprocess.Popen([sys.executable, str(HERE / "stand_in_up.py"), json.dumps(commands), "5"],
                              stderr=log_file, process_group=0)
    return up, log_path


@pytest.mark.integration
def test_kill_a_child_and_see_it_restarted_then_sigint_stops_all(tmp_path: Path) -> None:
    up, log_path = start_up(tmp_path, ("twin", "detector"))
    try:
        wait_for(lambda: bool(pids(tmp_path, "twin") and pids(tmp_path, "detector")), "both children started")
        (first,) = pids(tmp_path, "twin")
        os.kill(first, signal.SIGKILL)
        wait_for(lambda: len(pids(tmp_path, "twin")) == 2, "twin restarted")
        second = next(p for p in pids(tmp_path, "twin") if p != first)
        (detector,) = pids(tmp_path, "detector")  # the others were left alone

        up.send_signal(signal.SIGINT)
        assert up.wait(timeout=DEADLINE) == 0
    finally:
        if up.poll() is None:
            os.killpg(up.pid, signal.SIGKILL)
            up.wait()
    log = log_path.read_text()
    assert "twin exited with signal SIGKILL; restarting in" in log
    assert "detector exited" not in log
    assert "twin stopped (code 0)" in log
    assert "detector stopped (code 0)" in log
    assert "all stopped" in log
    assert gone(second)
    assert gone(detector)


@pytest.mark.integration
def test_a_hangup_stops_all_cleanly(tmp_path: Path) -> None:
    up, log_path = start_up(tmp_path, ("memory",))
    try:
        wait_for(lambda: bool(pids(tmp_path, "memory")), "the child started")
        up.send_signal(signal.SIGHUP)
        assert up.wait(timeout=DEADLINE) == 0
    finally:
        if up.poll() is None:
            os.killpg(up.pid, signal.SIGKILL)
            up.wait()
    assert "memory stopped (code 0)" in log_path.read_text()


@pytest.mark.skipif(sys.platform != "linux", reason="the parent-death signal is Linux's")
@pytest.mark.integration
def test_children_do_not_outlive_a_killed_supervisor(tmp_path: Path) -> None:
    up, _ = start_up(tmp_path, ("agent-a", "agent-b"))
    try:
        wait_for(lambda: bool(pids(tmp_path, "agent-a") and pids(tmp_path, "agent-b")), "both children started")
        children = pids(tmp_path, "agent-a") + pids(tmp_path, "agent-b")
        os.kill(up.pid, signal.SIGKILL)
        up.wait(timeout=DEADLINE)
        wait_for(lambda: all(gone(pid) for pid in children), "the children gone")
    finally:
        for pid in pids(tmp_path, "agent-a") + pids(tmp_path, "agent-b"):
            if not gone(pid):
                os.kill(pid, signal.SIGKILL)
