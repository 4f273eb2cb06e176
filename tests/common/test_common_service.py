"""aura.common.service: the loop survives bad input; SIGINT and SIGTERM stop a service cleanly."""

import logging
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from aura.common.bus import Inbox, Message, open_bus
from aura.common.config import BusConfig
from aura.common.schemas import Telemetry, decode, encode
from aura.common.service import run_loop, shutdown_on_signals

DEADLINE = 30.0


def message(payload: bytes, key: str = "aura/telemetry/real") -> Message:
    return Message(tag=key, key=key, payload=payload)


def test_inbox_is_bounded_and_drops_the_oldest() -> None:
    inbox = Inbox(capacity=2)
    for i in range(5):
        inbox.put(message(bytes([i])))
    assert (len(inbox), inbox.dropped) == (2, 3)
    assert [m.payload for m in (inbox.get(timeout=0), inbox.get(timeout=0)) if m] == [b"\x03", b"\x04"]
    assert inbox.get(timeout=0) is None
    assert len(inbox) == 0


def test_run_loop_logs_bad_payloads_and_failures_and_carries_on(caplog: pytest.LogCaptureFixture) -> None:
    inbox = Inbox()
    stop = threading.Event()
    handled: list[int] = []

    def handle(m: Message) -> None:
        payload = decode(m.payload, Telemetry)
        if payload.seq == 2:
            raise RuntimeError("a bug in the handler")
        handled.append(payload.seq)
        if payload.seq == 3:
            stop.set()

    for data in (encode(Telemetry(seq=1)), b"\xc1", encode(Telemetry(seq=2)), encode(Telemetry(seq=3))):
        inbox.put(message(data))
    log = logging.getLogger("test.service.loop")
    with caplog.at_level(logging.WARNING, logger="test.service.loop"):
        run_loop(inbox, handle, stop, log)  # returns once seq 3 set the stop event
    assert handled == [1, 3]
    records = [r for r in caplog.records if r.name == "test.service.loop"]
    assert [r.levelno for r in records] == [logging.WARNING, logging.ERROR, logging.WARNING]
    assert "dropped or failed in all: " in records[2].getMessage()  # the drop counter, on the way out
    assert "payload:aura/telemetry/real 1" in records[2].getMessage()
    assert "failed:aura/telemetry/real 1" in records[2].getMessage()
    assert "ignored a payload on aura/telemetry/real: not an AURA payload" in records[0].getMessage()
    assert "failed to handle a message on aura/telemetry/real" in records[1].getMessage()
    assert records[1].exc_info is not None
    assert "a bug in the handler" in str(records[1].exc_info[1])


def test_run_loop_ticks_on_wall_clock_and_survives_a_failing_tick(caplog: pytest.LogCaptureFixture) -> None:
    stop = threading.Event()
    ticks: list[float] = []

    def tick(now: float) -> None:
        ticks.append(now)
        if len(ticks) == 1:
            raise RuntimeError("tick trouble")
        if len(ticks) == 3:
            stop.set()

    with caplog.at_level(logging.ERROR, logger="test.service.tick"):
        run_loop(Inbox(), lambda m: None, stop, logging.getLogger("test.service.tick"), tick=tick,
                 tick_interval=0.01)
    assert len(ticks) == 3
    assert ticks == sorted(ticks)
    assert any("periodic work failed" in r.getMessage() for r in caplog.records)


def test_run_loop_returns_at_once_when_already_stopped() -> None:
    stop = threading.Event()
    stop.set()
    inbox = Inbox()
    inbox.put(message(b"x"))
    run_loop(inbox, lambda m: pytest.fail("handled after stop"), stop, logging.getLogger("test.service"))
    assert len(inbox) == 1


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_shutdown_on_signals_sets_the_event_and_restores_handlers(signum: signal.Signals) -> None:
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    with shutdown_on_signals() as stop:
        assert not stop.is_set()
        assert signal.getsignal(signum) is not before[signum]
        os.kill(os.getpid(), signum)
        assert stop.wait(DEADLINE)
    assert {s: signal.getsignal(s) for s in before} == before


def test_shutdown_on_signals_off_the_main_thread_installs_nothing() -> None:
    before = signal.getsignal(signal.SIGTERM)
    seen: list[bool] = []

    def body() -> None:
        with shutdown_on_signals() as stop:
            seen.append(signal.getsignal(signal.SIGTERM) is before and not stop.is_set())

    thread = threading.Thread(target=body)
    thread.start()
    thread.join(DEADLINE)
    assert seen == [True]


SERVICE = textwrap.dedent("""
    import logging
    import sys

    from aura.common.bus import Inbox, open_bus
    from aura.common.config import BusConfig
    from aura.common.logs import setup_logging
    from aura.common.service import run_loop, shutdown_on_signals

    setup_logging("INFO")
    endpoint, root = sys.argv[1], sys.argv[2]
    log = logging.getLogger("aura.detector")
    with shutdown_on_signals() as stop, open_bus(BusConfig(connect=[endpoint], root=root), "detector") as bus:
        inbox = Inbox()
        bus.subscribe(bus.keys.detector_control, inbox)
        run_loop(inbox, lambda message: None, stop, log, tick=lambda now: None)
    print("stopped cleanly", flush=True)
""")


def health_event(inbox: Inbox, wanted: tuple[str, str], proc: subprocess.Popen[str]) -> None:
    end = time.monotonic() + DEADLINE
    while time.monotonic() < end:
        got = inbox.get(timeout=0.1)
        if got is not None and (got.key, got.payload.decode()) == wanted:
            return
        if wanted[1] == "up" and proc.poll() is not None:
            pytest.fail(f"the service exited early: {proc.communicate()}")
    pytest.fail(f"gave up waiting for {wanted}")


@pytest.mark.integration
@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_a_service_process_stops_cleanly_on_a_signal(
    tmp_path: Path, signum: signal.Signals, free_port: Callable[[], int], bus_root: str,
) -> None:
    script = tmp_path / "tiny_service.py"
    script.write_text(SERVICE, encoding="utf-8")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    root = bus_root
    with open_bus(BusConfig(listen=[endpoint], root=root), "operator") as bus:
        inbox = Inbox()
        bus.watch_health(inbox)
        proc = subprocess.Popen(
            [sys.executable, str(script), endpoint, root], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
            text=True, start_new_session=True,
        )
        try:
            token = bus.keys.health("detector")
            health_event(inbox, (token, "up"), proc)  # signal handlers are in place before the token
            proc.send_signal(signum)
            out, err = proc.communicate(timeout=DEADLINE)
            health_event(inbox, (token, "down"), proc)
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.communicate()
    assert proc.returncode == 0, err
    assert "stopped cleanly" in out
    assert f"received {signum.name}, stopping" in err
    assert "Traceback" not in err


def test_run_loop_counts_what_a_full_inbox_let_go(caplog: pytest.LogCaptureFixture) -> None:
    inbox = Inbox(capacity=2)
    for i in range(5):
        inbox.put(message(bytes([i])))
    stop = threading.Event()
    log = logging.getLogger("test.service.full")
    with caplog.at_level(logging.WARNING, logger="test.service.full"):
        run_loop(inbox, lambda m: stop.set() if m.payload == b"\x04" else None, stop, log)
    assert any("inbox_full 3" in r.getMessage() for r in caplog.records)
