"""An anomaly outlives a detector killed right after it, while no one has heard it (aura.common.outbox).

The scenario the advanced publisher's cache cannot cover: Agent A is down when the detector publishes an
anomaly, and the detector is killed before Agent A is back. With a state file the detector keeps its outbox
beside it and puts the anomaly again when it restarts; without one (as before the outbox) the anomaly is lost.
"""

import contextlib
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from aura.common.bus import Inbox, open_bus
from aura.common.config import BusConfig
from aura.common.schemas import Anomaly, decode
from aura.services.detector.residuals import default_channels

pytestmark = [pytest.mark.integration, pytest.mark.slow]
CH = default_channels("vectored")
DT = 0.1


@contextlib.contextmanager
def detector(tmp: Path, port: int, root: str, model_file: Path, state: bool) -> Iterator[subprocess.Popen[bytes]]:
    env = {**os.environ, "AURA_BUS__ROOT": root, "AURA_DETECTOR__SETTLING_S": "0"}
    env.pop("AURA_CONFIG", None)
    argv = [sys.executable, "-m", "aura", "detector", "--connect", f"tcp/127.0.0.1:{port}", "--model", str(model_file)]
    if state:
        argv += ["--state-file", str(tmp / "state.json")]
    with (tmp / "detector.log").open("ab") as log:
        proc = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True)
    try:
        yield proc
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)


def until(condition: Any, what: str, deadline: float = 60.0) -> None:
    end = time.monotonic() + deadline
    while not condition():
        if time.monotonic() > end:
            pytest.fail(f"gave up waiting for {what}")
        time.sleep(0.02)


@pytest.mark.parametrize("state", [True, False], ids=["outbox", "no-outbox"])
def test_an_anomaly_published_to_no_one_survives_its_detector_killed(tmp_path: Path, model: Any, make_pair: Any,
                                                                      free_port: Any, bus_root: str,
                                                                      state: bool) -> None:
    model_file = tmp_path / "model.json"
    model.save(model_file)
    port = free_port()
    log = tmp_path / "detector.log"
    hub = BusConfig(listen=[f"tcp/127.0.0.1:{port}"], root=bus_root)
    with open_bus(hub, "telemetry") as bus:
        with detector(tmp_path, port, bus_root, model_file, state) as proc:
            until(lambda: "detector" in bus.alive(timeout=0.3), "the detector's token")
            time.sleep(0.3)  # its telemetry subscriptions reach the hub
            shift = np.zeros(len(CH))
            shift[CH.index("vn")] = 1.5
            i = 0

            def raised() -> bool:
                nonlocal i
                real, twin = make_pair(i * DT, shift if i >= 40 else None)
                bus.put(bus.keys.telemetry_real, real)
                bus.put(bus.keys.telemetry_twin, twin)
                i += 1
                return log.exists() and "(residual test)" in log.read_text()

            until(raised, "the detector's anomaly in its log")
            os.killpg(proc.pid, signal.SIGKILL)  # before anyone subscribed to <root>/anomaly
            proc.wait(timeout=10)
        with detector(tmp_path, port, bus_root, model_file, state):
            until(lambda: "detector" in bus.alive(timeout=0.3), "the restarted detector's token")
            with open_bus(BusConfig(connect=[f"tcp/127.0.0.1:{port}"], root=bus_root), "agent_a") as agent_a:
                inbox = Inbox()
                agent_a.subscribe(agent_a.keys.anomaly, inbox, tag="anomaly")  # Agent A back, asking the caches
                got = inbox.get(timeout=8.0)
    if state:
        assert got is not None, "the anomaly was lost with its detector"
        assert decode(got.payload, Anomaly).onset_t >= 40 * DT
    else:
        assert got is None  # the loss the outbox closes: the cache died with its publisher
