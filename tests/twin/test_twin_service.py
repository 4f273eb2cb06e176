"""`aura twin` as a real process on a Zenoh peer pair over loopback; and its handler without Zenoh."""

import contextlib
import os
import queue
import signal
import socket
import subprocess
import sys
import time
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
import zenoh

from aura.common.bus import Message, zenoh_config
from aura.common.config import BusConfig
from aura.common.schemas import Telemetry, decode, encode
from aura.common.vehicle import LinkModel, Simulation, load_params
from aura.services.twin.config import TwinSettings
from aura.services.twin.core import Twin
from aura.services.twin.service import Handler

DEADLINE = 30.0  # generous: the machine is shared; nothing is asserted about how fast it was


def samples(seconds: float) -> list[Telemetry]:
    link = LinkModel(frame="vectored")
    return [x for s in Simulation("bluerov2", pilot="mission", seed=3).run(seconds) if (x := link(s)) is not None]


def test_handler_publishes_one_twin_sample_per_real_one_and_skips_bad_payloads() -> None:
    out: list[Telemetry] = []
    handler = Handler(Twin(load_params("bluerov2"), TwinSettings()), out.append)
    real = samples(2.0)
    handler(Message("real", "aura/telemetry/real", b"\x93not a payload"))
    handler(Message("real", "aura/telemetry/real", encode(Telemetry(t=1.0, source="twin"))))
    for s in real:
        handler(Message("real", "aura/telemetry/real", encode(s)))
    assert [p.t for p in out] == [s.t for s in real]
    assert handler.twin.stats["bad:payload"] == 1 and handler.twin.stats["bad:source"] == 1
    assert len(handler.latencies) == len(real)


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_for(condition: Callable[[], bool], what: str) -> None:
    end = time.monotonic() + DEADLINE
    while not condition():
        if time.monotonic() > end:
            pytest.fail(f"gave up waiting for {what}")
        time.sleep(0.02)


@contextlib.contextmanager
def twin_process(tmp_path: Path, root: str, endpoint: str) -> Iterator[subprocess.Popen[bytes]]:
    config = tmp_path / "aura.toml"
    config.write_text(f'[bus]\nroot = "{root}"\n\n[twin]\nparams = "bluerov2"\nreanchor_period = 5.0\n')
    env = {k: v for k, v in os.environ.items() if not k.startswith("AURA_")}
    with (tmp_path / "twin.log").open("wb") as output:
        proc = subprocess.Popen(
            [sys.executable, "-m", "aura", "twin", "--config", str(config), "--listen", endpoint, "--log-level",
             "INFO"], env=env, stdout=output, stderr=subprocess.STDOUT, start_new_session=True,
        )
    try:
        yield proc
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGTERM)
            try:
                proc.wait(timeout=DEADLINE)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(timeout=DEADLINE)


@pytest.mark.integration
def test_aura_twin_answers_every_real_sample_over_zenoh(tmp_path: Path) -> None:
    root = f"test{uuid.uuid4().hex[:8]}/aura"
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    got: queue.Queue[bytes] = queue.Queue()
    real = samples(6.0)
    with twin_process(tmp_path, root, endpoint) as proc, \
            zenoh.open(zenoh_config(BusConfig(connect=[endpoint], root=root))) as session:
        def twin_up() -> bool:
            assert proc.poll() is None, (tmp_path / "twin.log").read_text()
            return any(r.ok is not None for r in session.liveliness().get(f"{root}/health/twin", timeout=1.0))

        wait_for(twin_up, "the twin's liveliness token")
        session.declare_subscriber(f"{root}/telemetry/twin", lambda s: got.put(s.payload.to_bytes()))
        pub = session.declare_publisher(f"{root}/telemetry/real")
        # The token comes before the twin's subscriber: repeat the first sample until it is answered
        # (a repeated t is predicted again, not dropped).
        end = time.monotonic() + DEADLINE
        first: bytes | None = None
        while first is None and time.monotonic() < end:
            pub.put(encode(real[0]))
            with contextlib.suppress(queue.Empty):
                first = got.get(timeout=0.2)
        assert first is not None, "the twin never answered"
        while not got.empty():
            got.get_nowait()
        pub.put(b"garbage that is not msgpack")
        for s in real[1:]:
            pub.put(encode(s))
        answers = []
        for _ in real[1:]:
            answers.append(decode(got.get(timeout=DEADLINE), Telemetry))
        assert [a.t for a in answers] == [s.t for s in real[1:]]
        assert all(a.source == "twin" and a.vehicle == "rov1" and "servo1" in a.values for a in answers)
        assert sum(a.reanchored for a in answers) >= 1  # the schedule, every 5 s
        os.killpg(proc.pid, signal.SIGTERM)
        assert proc.wait(timeout=DEADLINE) == 0
    assert "ignored a payload" in (tmp_path / "twin.log").read_text()


def test_cli_refuses_a_bad_configuration_before_opening_a_session(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from aura.services.twin.cli import app

    config = tmp_path / "aura.toml"
    config.write_text("[twin]\n")
    runner = CliRunner()
    for args, message in [
        (["--params", "no_such_vehicle"], "neither a built-in set"),
        (["--params", "bluerov2", "--frame", "vectored_6dof"], "frame vectored_6dof"),
        (["--input", "telepathy"], "input"),
        (["--reanchor-period", "-1"], "reanchor_period"),
    ]:
        result = runner.invoke(app, ["--config", str(config), *args])
        assert result.exit_code == 2, (args, result.output)
        assert message in result.output, (args, result.output)
