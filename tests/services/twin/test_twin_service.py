"""`aura twin` as a real process on a Zenoh peer pair over loopback; and its handler without Zenoh."""

import contextlib
import os
import queue
import signal
import time
from pathlib import Path
from typing import Any

import pytest
import zenoh

from aura.common.bus import Message, zenoh_config
from aura.common.config import BusConfig
from aura.common.schemas import Telemetry, decode, encode
from aura.common.vehicle import load_params
from aura.services.twin.config import TwinSettings
from aura.services.twin.core import Twin
from aura.services.twin.service import Handler
from aura.sim.link_model import LinkModel
from aura.sim.simulation import Simulation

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


def twin_process(aura: Any, tmp_path: Path, root: str, endpoint: str) -> Any:
    config = tmp_path / "aura.toml"
    config.write_text(f'[bus]\nroot = "{root}"\n\n[twin]\nparams = "bluerov2"\nreanchor_period = 5.0\n')
    return aura(["twin", "--config", str(config), "--listen", endpoint, "--log-level", "INFO"])


@pytest.mark.integration
def test_aura_twin_answers_every_real_sample_over_zenoh(
    tmp_path: Path, free_port: Any, bus_root: str, aura: Any, wait_for: Any,
) -> None:
    root = bus_root
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    got: queue.Queue[bytes] = queue.Queue()
    real = samples(6.0)
    with twin_process(aura, tmp_path, root, endpoint) as proc, \
            zenoh.open(zenoh_config(BusConfig(connect=[endpoint], root=root))) as session:
        def twin_up() -> bool:
            assert proc.poll() is None, (tmp_path / "twin.log").read_text()
            return any(r.ok is not None for r in session.liveliness().get(f"{root}/health/twin", timeout=1.0))

        wait_for(twin_up, "the twin's liveliness token", deadline=DEADLINE, poll=0.02)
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
