"""`aura telemetry` on a live UDP link: CRC-valid frames no vehicle sends never become samples."""

import itertools
import queue
import socket
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import zenoh
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from aura.common.schemas import Telemetry, decode

pytestmark = pytest.mark.integration


def test_garbage_frames_on_the_wire_are_counted_not_published(
    tmp_path: Path, free_port: Callable[[int], int], aura: Any,
    wait_alive: Callable[[zenoh.Session, str, float], None], zenoh_session: Any,
) -> None:
    udp, zport = free_port(socket.SOCK_DGRAM), free_port(socket.SOCK_STREAM)
    endpoint = f"tcp/127.0.0.1:{zport}"
    vehicle = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    other = mavlink.MAVLink(None, srcSystem=7, srcComponent=1)
    got: queue.Queue[Telemetry] = queue.Queue()
    with (aura(["telemetry", "--mavlink", f"udpin:127.0.0.1:{udp}", "--listen", endpoint]),
          socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock, zenoh_session(connect=[endpoint]) as session):
        wait_alive(session, "aura/health/telemetry", time.monotonic() + 40.0)
        sub = session.declare_subscriber(
            "aura/telemetry/real", lambda s: got.put(decode(s.payload.to_bytes(), Telemetry)))

        def send(msg: Any, mav: Any = vehicle) -> None:
            sock.sendto(msg.pack(mav), ("127.0.0.1", udp))

        start = time.monotonic()
        for step in range(80):  # 4 s at 20 Hz, on the vehicle's clock from 100 s
            ms = 100_000 + step * 50
            if step % 20 == 0:
                send(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_SUBMARINE, 3, 209, 19, 4, 3))
                send(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_SUBMARINE, 3, 1, 0, 4, 3), other)
            send(mavlink.MAVLink_attitude_message(ms, 0.1, 0.0, 0.5, 0, 0, 0))
            send(mavlink.MAVLink_attitude_message(ms + 10, 0.9, 0.0, 0.5, 0, 0, 0), other)  # another system
            if step % 4 == 1:
                send(mavlink.MAVLink_attitude_message(ms + 20, 1e38, 0.0, 0.5, 0, 0, 0))  # no roll is 1e38 rad
                send(mavlink.MAVLink_servo_output_raw_message(ms + 20, 0, *([60_000] * 8)))
                send(mavlink.MAVLink_attitude_message(ms - 60_000, 0.7, 0.0, 0.5, 0, 0, 0))  # replayed
            if step == 40:
                send(mavlink.MAVLink_attitude_message(3_400_000_000, 0.1, 0.0, 0.5, 0, 0, 0))  # 39 days on
            time.sleep(max(0.0, start + (step + 1) * 0.05 - time.monotonic()))
        time.sleep(0.5)
        sub.undeclare()
    samples = []
    while not got.empty():
        samples.append(got.get_nowait())
    assert len(samples) >= 25
    assert all(99.9 <= s.t <= 104.1 for s in samples)
    assert all(a.t < b.t for a, b in itertools.pairwise(samples))
    assert {round(s.values["roll"].value, 6) for s in samples} == {0.1}
    assert all("servo1" not in s.values for s in samples)
    log = (tmp_path / "telemetry.log").read_text()
    assert "Traceback" not in log and "went back" not in log
    assert log.count("rejected a") <= 2  # one line per kind of bad frame, however many came
    assert log.count("another submarine") == 1
    assert "0 reboots" in log and "implausible" in log
