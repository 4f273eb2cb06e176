"""Helpers for tests that start `aura` processes on loopback: free ports, processes, liveliness."""

import contextlib
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
import zenoh

ProcessFactory = Callable[[list[str]], contextlib.AbstractContextManager[subprocess.Popen[bytes]]]


def _free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


@pytest.fixture
def free_port() -> Callable[[int], int]:
    """A port nobody listens on now: free_port(socket.SOCK_DGRAM) or free_port(socket.SOCK_STREAM)."""
    return _free_port


@pytest.fixture
def aura(tmp_path: Path) -> ProcessFactory:
    """`aura ARGS` in its own process group, output in tmp_path/<command>.log, stopped on a deadline."""

    @contextlib.contextmanager
    def start(args: list[str]) -> Iterator[subprocess.Popen[bytes]]:
        env = {k: v for k, v in os.environ.items() if not k.startswith("AURA_")}
        with (tmp_path / f"{args[0]}.log").open("wb") as out:
            proc = subprocess.Popen([sys.executable, "-m", "aura", *args], cwd=tmp_path, env=env, stdout=out,
                                    stderr=subprocess.STDOUT, start_new_session=True)
        try:
            yield proc
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGTERM)
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(timeout=5)

    return start


def _wait_alive(session: zenoh.Session, key: str, deadline: float) -> None:
    seen = threading.Event()

    def on_token(sample: Any) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            seen.set()

    with session.liveliness().declare_subscriber(key, on_token, history=True):
        assert seen.wait(max(0.0, deadline - time.monotonic())), f"{key} never came up"


@pytest.fixture
def wait_alive() -> Callable[[zenoh.Session, str, float], None]:
    """Block until the liveliness token `key` is up, or fail at `deadline` (monotonic)."""
    return _wait_alive
