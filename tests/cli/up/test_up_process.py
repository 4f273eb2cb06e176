"""`aura up`'s supervisor as a real process: a killed child comes back, SIGINT stops everything."""

import functools
import os
import signal
import sys
from pathlib import Path
from typing import Any

import pytest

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


def pids(folder: Path, name: str) -> list[int]:
    return sorted(int(p.suffix[1:]) for p in folder.glob(f"{name}.*"))


def gone(pid: int) -> bool:
    """No such process, or only its zombie left for whoever reaps it."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:
        return True
    return stat.rsplit(")", 1)[1].split()[0] == "Z"


def child_commands(tmp_path: Path, names: tuple[str, ...]) -> dict[str, list[str]]:
    return {name: [sys.executable, "-c", CHILD, name, str(tmp_path)] for name in names}


@pytest.fixture
def wait(wait_for: Any) -> Any:
    return functools.partial(wait_for, deadline=DEADLINE)


@pytest.mark.integration
def test_kill_a_child_and_see_it_restarted_then_sigint_stops_all(tmp_path: Path, supervisor: Any, wait: Any) -> None:
    up, log_path = supervisor(child_commands(tmp_path, ("twin", "detector")))
    wait(lambda: bool(pids(tmp_path, "twin") and pids(tmp_path, "detector")), "both children started")
    (first,) = pids(tmp_path, "twin")
    os.kill(first, signal.SIGKILL)
    wait(lambda: len(pids(tmp_path, "twin")) == 2, "twin restarted")
    second = next(p for p in pids(tmp_path, "twin") if p != first)
    (detector,) = pids(tmp_path, "detector")  # the others were left alone

    up.send_signal(signal.SIGINT)
    assert up.wait(timeout=DEADLINE) == 0
    log = log_path.read_text()
    assert "twin exited with signal SIGKILL; restarting in" in log
    assert "detector exited" not in log
    assert "twin stopped (code 0)" in log
    assert "detector stopped (code 0)" in log
    assert "all stopped" in log
    assert gone(second)
    assert gone(detector)


@pytest.mark.integration
def test_a_hangup_stops_all_cleanly(tmp_path: Path, supervisor: Any, wait: Any) -> None:
    up, log_path = supervisor(child_commands(tmp_path, ("memory",)))
    wait(lambda: bool(pids(tmp_path, "memory")), "the child started")
    up.send_signal(signal.SIGHUP)
    assert up.wait(timeout=DEADLINE) == 0
    assert "memory stopped (code 0)" in log_path.read_text()


@pytest.mark.skipif(sys.platform != "linux", reason="the parent-death signal is Linux's")
@pytest.mark.integration
def test_children_do_not_outlive_a_killed_supervisor(tmp_path: Path, supervisor: Any, wait: Any) -> None:
    up, _ = supervisor(child_commands(tmp_path, ("agent-a", "agent-b")))
    try:
        wait(lambda: bool(pids(tmp_path, "agent-a") and pids(tmp_path, "agent-b")), "both children started")
        children = pids(tmp_path, "agent-a") + pids(tmp_path, "agent-b")
        os.kill(up.pid, signal.SIGKILL)
        up.wait(timeout=DEADLINE)
        wait(lambda: all(gone(pid) for pid in children), "the children gone")
    finally:
        for pid in pids(tmp_path, "agent-a") + pids(tmp_path, "agent-b"):
            if not gone(pid):
                os.kill(pid, signal.SIGKILL)
