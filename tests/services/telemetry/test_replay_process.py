"""`aura telemetry --mavlink small.tlog --replay-speed max` as a process: a real log onto Zenoh, then it exits."""

import queue
import socket
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from aura.common.schemas import Telemetry, decode

# The real ArduSub log beside the checkout (../shared), wherever the checkout is.
SMALL = next((p for p in (Path(__file__).resolve().parents[4] / "shared/data/ardusub/small.tlog",
                          Path("/work/shared/data/ardusub/small.tlog")) if p.is_file()),
             Path("/work/shared/data/ardusub/small.tlog"))
pytestmark = [pytest.mark.integration,
              pytest.mark.skipif(not SMALL.is_file(), reason="the shared ArduSub log is not on this machine")]


def test_replay_of_a_real_log_reaches_a_subscriber(
    free_port: Callable[[int], int], aura: Any, zenoh_session: Any,
) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port(socket.SOCK_STREAM)}"
    got: queue.Queue[bytes] = queue.Queue()
    with zenoh_session(listen=[endpoint]) as session:
        # The subscriber is there first, and the service connects to it: no sample is published unseen.
        sub = session.declare_subscriber("aura/telemetry/real", lambda s: got.put(s.payload.to_bytes()))
        with aura(["telemetry", "--mavlink", str(SMALL), "--replay-speed", "max", "--connect", endpoint]) as tel:
            assert tel.wait(timeout=60) == 0  # it stops by itself at the end of the log
        sub.undeclare()
    samples = [decode(got.get_nowait(), Telemetry) for _ in range(got.qsize())]
    assert len(samples) >= 0.98 * 2625  # 262 s of log at 10 Hz
    assert samples[-1].t == pytest.approx(952.8)
    assert {s.frame for s in samples} == {"vectored_6dof"}
    assert [s.seq for s in samples] == sorted(s.seq for s in samples)
