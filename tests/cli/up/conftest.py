"""Fixtures for `aura up`'s process tests: the real supervisor over stand-in children."""

import json
import os
import signal
import subprocess
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

HERE = Path(__file__).parent
# The stand-in supervisor's escalation: SIGINT, SIGTERM after STOP, SIGKILL after KILL more; the services
# first, then the router. A loaded machine may need all of it for a shutdown that is still clean.
STOP_TIMEOUT_S = 5.0
KILL_TIMEOUT_S = 2.0


@pytest.fixture
def supervisor(tmp_path: Path) -> Iterator[Callable[[dict[str, list[str]]], tuple[subprocess.Popen[bytes], Path]]]:
    """supervisor(commands): stand_in_up.py over `commands` in its own process group, its log in
    tmp_path/up.log; killed with its group at the end of the test if it is still running."""
    started: list[subprocess.Popen[bytes]] = []

    def start(commands: dict[str, list[str]]) -> tuple[subprocess.Popen[bytes], Path]:
        log_path = tmp_path / "up.log"
        with log_path.open("w") as log_file:
            up = subprocess.Popen([sys.executable, str(HERE / "stand_in_up.py"), json.dumps(commands),
                                   str(STOP_TIMEOUT_S), str(KILL_TIMEOUT_S)],
                                  stderr=log_file, process_group=0)
        started.append(up)
        return up, log_path

    yield start
    for up in started:
        if up.poll() is None:
            os.killpg(up.pid, signal.SIGKILL)
            up.wait()


@pytest.fixture
def longest_stop_s() -> float:
    """How long the stand-in supervisor may take to stop everything once it has SIGINT."""
    return 2 * (STOP_TIMEOUT_S + 2 * KILL_TIMEOUT_S)
