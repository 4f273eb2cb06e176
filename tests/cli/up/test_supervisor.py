"""The supervisor's process handling on stand-in children (tiny Python scripts), in this process."""

import logging
import os
import signal
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from aura.up import RestartPolicy, Supervisor

FAST = RestartPolicy(initial=0.1, factor=2.0, maximum=0.4, stable_after=60.0)
DEADLINE = 8.0


def until(condition: Callable[[], bool], supervisor: Supervisor | None = None) -> None:
    """Step the supervisor until ``condition`` holds; fail after a deadline rather than hang."""
    end = time.monotonic() + DEADLINE
    while not condition():
        if time.monotonic() > end:
            pytest.fail("condition not reached before the deadline")
        if supervisor is not None:
            supervisor.step()
        time.sleep(0.02)


def script(code: str) -> list[str]:
    return [sys.executable, "-c", code]


def test_a_crashing_child_is_restarted_and_the_log_names_it(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    runs = tmp_path / "runs"
    crash = script(f"import sys; open({str(runs)!r}, 'a').write('x'); sys.exit(3)")
    supervisor = Supervisor({"crashy": crash}, policy=FAST, stop_timeout=2.0, kill_timeout=1.0)
    with caplog.at_level(logging.INFO, logger="aura.up"):
        until(lambda: runs.exists() and len(runs.read_text()) >= 3, supervisor)
        supervisor.stop_all()
    lines = [r.getMessage() for r in caplog.records if "exited" in r.getMessage()]
    assert lines[0] == "crashy exited with code 3; restarting in 0.1 s (restart 1)"
    assert lines[1] == "crashy exited with code 3; restarting in 0.2 s (restart 2)"
    assert supervisor.plan.states["crashy"].restarts >= 2


def test_stop_sends_sigint_first(tmp_path: Path) -> None:
    mark = tmp_path / "interrupted"
    ready = tmp_path / "ready"
    code = (
        "import pathlib, signal, time\n"
        f"def on_int(*_): pathlib.Path({str(mark)!r}).touch(); raise SystemExit(0)\n"
        "signal.signal(signal.SIGINT, on_int)\n"
        f"pathlib.Path({str(ready)!r}).touch()\n"
        "while True: time.sleep(1)\n"
    )
    supervisor = Supervisor({"polite": script(code)}, policy=FAST, stop_timeout=5.0, kill_timeout=1.0)
    until(ready.exists, supervisor)
    child = supervisor.children["polite"]
    supervisor.stop_all()
    assert mark.exists()
    assert child.poll() == 0
    assert supervisor.children == {}


def test_a_child_that_ignores_sigint_is_terminated_after_the_deadline(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    ready = tmp_path / "ready"
    code = (
        "import pathlib, signal, time\n"
        "signal.signal(signal.SIGINT, signal.SIG_IGN)\n"
        f"pathlib.Path({str(ready)!r}).touch()\n"
        "while True: time.sleep(1)\n"
    )
    supervisor = Supervisor({"stubborn": script(code)}, policy=FAST, stop_timeout=0.3, kill_timeout=2.0)
    until(ready.exists, supervisor)
    child = supervisor.children["stubborn"]
    with caplog.at_level(logging.INFO, logger="aura.up"):
        supervisor.stop_all()
    assert child.poll() == -signal.SIGTERM
    assert "stubborn still running; sending SIGTERM" in caplog.text


def test_each_child_has_its_own_process_group(tmp_path: Path) -> None:
    ready = tmp_path / "ready"
    code = f"import pathlib, time; pathlib.Path({str(ready)!r}).touch(); time.sleep(60)"
    supervisor = Supervisor({"a": script(code)}, policy=FAST, stop_timeout=2.0)
    until(ready.exists, supervisor)
    pid = supervisor.children["a"].pid
    try:
        assert os.getpgid(pid) == pid
        assert os.getpgid(pid) != os.getpgid(0)
    finally:
        supervisor.stop_all()


def test_a_missing_executable_is_retried_not_fatal(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    supervisor = Supervisor({"ghost": [str(tmp_path / "no-such-program")]}, policy=FAST)
    with caplog.at_level(logging.INFO, logger="aura.up"):
        until(lambda: supervisor.plan.states["ghost"].restarts >= 2, supervisor)
    assert "ghost could not start" in caplog.text
    assert supervisor.children == {}


def test_the_hub_stops_after_the_services(tmp_path: Path) -> None:
    order = tmp_path / "order"

    def child(name: str) -> list[str]:
        return script(
            "import pathlib, signal, time\n"
            f"def on_int(*_): open({str(order)!r}, 'a').write('{name} '); raise SystemExit(0)\n"
            "signal.signal(signal.SIGINT, on_int)\n"
            f"pathlib.Path({str(tmp_path / name)!r}).touch()\n"
            "while True: time.sleep(1)\n"
        )

    commands = {"hub": child("hub"), "a": child("a"), "b": child("b")}
    supervisor = Supervisor(commands, policy=FAST, stop_timeout=5.0, last=("hub",))
    until(lambda: all((tmp_path / n).exists() for n in commands), supervisor)
    supervisor.stop_all()
    stopped = order.read_text().split()
    assert sorted(stopped[:2]) == ["a", "b"]
    assert stopped[2] == "hub"
