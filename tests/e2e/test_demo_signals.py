"""`aura demo` killed or hung up mid-dive stops the services it started, which run in process groups of
their own and would otherwise outlive it."""

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest


def _children(pid: int) -> set[int]:
    found = set()
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue  # gone meanwhile
        if int(stat.rsplit(")", 1)[1].split()[1]) == pid:  # the field after the state: the parent's pid
            found.add(int(entry.name))
    return found


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


@pytest.mark.integration
@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads the process table from /proc")
@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP], ids=["SIGTERM", "SIGHUP"])
def test_a_demo_that_is_killed_stops_every_service_it_started(tmp_path: Path, signum: int) -> None:
    demo = subprocess.Popen([sys.executable, "-m", "aura", "demo", "--data-dir", str(tmp_path)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    started: set[int] = set()
    try:
        deadline = time.monotonic() + 90.0
        while len(started) < 5 and time.monotonic() < deadline:  # router, memory, the agents, a vehicle service
            started |= _children(demo.pid)
            time.sleep(0.2)
        assert len(started) >= 5, f"the demo started {len(started)} processes"

        demo.send_signal(signum)
        assert demo.wait(timeout=60.0) != 0

        left = {pid for pid in started if _alive(pid)}
        assert not left, f"still running after the demo ended: {sorted(left)}"
    finally:
        if demo.poll() is None:
            demo.kill()
            demo.wait()
        for pid in started:  # each leads a process group of its own
            with contextlib.suppress(OSError):
                os.killpg(pid, signal.SIGKILL)
