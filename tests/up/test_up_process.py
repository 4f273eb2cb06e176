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
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


@pytest.mark.integration
def test_kill_a_child_and_see_it_restarted_then_sigint_stops_all(tmp_path: Path) -> None:
    commands = {name: [sys.executable, "-c", CHILD, name, str(tmp_path)] for name in ("twin", "detector")}
    log_path = tmp_path / "up.log"
    with log_path.open("w") as log_file:
        up = subprocess.Popen([sys.executable, str(HERE / "stand_in_up.py"), json.dumps(commands), "5"],
                              stderr=log_file, process_group=0)
    try:
        wait_for(lambda: all(pids(tmp_path, n) for n in commands), "both children started")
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
