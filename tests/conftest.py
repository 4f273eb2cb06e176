"""Fixtures for tests that start `aura` processes and Zenoh peers on loopback: free ports, a fresh key root,
processes in their own process group stopped on a deadline, waiting for a condition or a liveliness token.

pytest runs with --import-mode=importlib, so tests cannot import a helper module; fixtures are how they share."""

import contextlib
import json
import os
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import pytest
import zenoh

from aura.common.bus import Bus
from aura.common.bus import free_port as _free_port_on_loopback
from aura.common.config import BusConfig
from aura.common.service import stop_process_group

DEADLINE = 30.0  # generous on a shared machine; nothing is asserted about speed


@pytest.fixture(scope="session")  # a pure function: any fixture may use it
def free_port() -> Callable[..., int]:
    """A port nobody listens on now: free_port() for TCP, free_port(socket.SOCK_DGRAM) for UDP."""
    return _free_port_on_loopback


@pytest.fixture
def bus_root() -> str:
    """A key root of the test's own, so that tests running side by side never hear each other."""
    return f"test{uuid.uuid4().hex[:8]}/aura"


def peer_config(root: str, *ports: int) -> BusConfig:
    return BusConfig(connect=[f"tcp/127.0.0.1:{p}" for p in ports], root=root)


@pytest.fixture(scope="session")  # a pure function: any fixture may use it
def peer() -> Callable[..., BusConfig]:
    """peer(root, port, ...): a test peer's bus configuration connecting to those loopback ports."""
    return peer_config


@pytest.fixture
def aura(tmp_path: Path) -> Callable[..., contextlib.AbstractContextManager[subprocess.Popen[bytes]]]:
    """aura(ARGS, env=..., log=..., clean=...): `python -m aura ARGS` in its own process group, output
    appended to `log` (default tmp_path/<command>.log), SIGTERM then SIGKILL at the end of the block.

    The child sees none of the caller's AURA_* variables (clean=True, the default) or all but AURA_CONFIG
    (clean=False); `env` is added on top."""

    @contextlib.contextmanager
    def start(args: list[str], *, env: Mapping[str, str] | None = None, log: Path | None = None,
              clean: bool = True) -> Iterator[subprocess.Popen[bytes]]:
        base = {k: v for k, v in os.environ.items() if not (k.startswith("AURA_") if clean else k == "AURA_CONFIG")}
        with (log or tmp_path / f"{args[0]}.log").open("ab") as out:
            proc = subprocess.Popen([sys.executable, "-m", "aura", *args], cwd=tmp_path, env={**base, **(env or {})},
                                    stdout=out, stderr=subprocess.STDOUT, start_new_session=True)
        try:
            yield proc
        finally:
            stop_process_group(proc)

    return start


def _wait_for(condition: Callable[[], bool], what: str, every: Callable[[], None] | None = None, *,
              deadline: float = DEADLINE, poll: float = 0.05) -> None:
    end = time.monotonic() + deadline
    while not condition():
        if time.monotonic() > end:
            pytest.fail(f"gave up waiting for {what}")
        if every is not None:
            every()
        time.sleep(poll)


@pytest.fixture(scope="session")  # a pure function: any fixture may use it
def wait_for() -> Callable[..., None]:
    """wait_for(condition, what, every=None, deadline=30, poll=0.05): fail the test if it never holds."""
    return _wait_for


@pytest.fixture(scope="session")  # a pure function: any fixture may use it
def wait_serving() -> Callable[..., None]:
    """wait_serving(bus, proc, log, service): until `service`'s liveliness token is up; fail at once, with the
    end of its log, if the process exits first."""

    def wait(bus: Bus, proc: subprocess.Popen[bytes], log: Path, service: str, deadline: float = DEADLINE) -> None:
        def up() -> bool:
            if proc.poll() is not None:
                pytest.fail(f"{service} exited with {proc.returncode}:\n{log.read_text()[-3000:]}")
            return service in bus.alive(timeout=0.5)

        _wait_for(up, f"{service}'s liveliness token", deadline=deadline)

    return wait


def _wait_alive(session: zenoh.Session, key: str, deadline: float) -> None:
    seen = threading.Event()

    def on_token(sample: Any) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            seen.set()

    with session.liveliness().declare_subscriber(key, on_token, history=True):
        assert seen.wait(max(0.0, deadline - time.monotonic())), f"{key} never came up"


@pytest.fixture(scope="session")  # a pure function: any fixture may use it
def wait_alive() -> Callable[[zenoh.Session, str, float], None]:
    """Block until the liveliness token `key` is up on a raw Zenoh session, or fail at `deadline` (monotonic)."""
    return _wait_alive


def _zenoh_session(*, connect: Sequence[str] = (), listen: Sequence[str] = ()) -> zenoh.Session:
    conf = zenoh.Config()
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    conf.insert_json5("scouting/multicast/enabled", "false")  # loopback only: never meet another test's peers
    return zenoh.open(conf)


@pytest.fixture(scope="session")  # a pure function: any fixture may use it
def zenoh_session() -> Callable[..., zenoh.Session]:
    """zenoh_session(connect=[...], listen=[...]): a raw Zenoh test peer, scouting off; use it in `with`."""
    return _zenoh_session
