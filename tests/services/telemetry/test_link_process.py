"""`aura telemetry` on a live link with a scripted vehicle: what it sends, and bad input on the wire."""

import itertools
import queue
import random
import socket
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import zenoh
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from aura.common.schemas import Telemetry, decode
from aura.services.telemetry.joining import SENT_TYPES

pytestmark = pytest.mark.integration


def test_telemetry_joins_as_a_listener_and_survives_bad_input(
    tmp_path: Path, free_port: Callable[[int], int], aura: Any,
    wait_alive: Callable[[zenoh.Session, str, float], None], zenoh_session: Any,
) -> None:
    udp, zport = free_port(socket.SOCK_DGRAM), free_port(socket.SOCK_STREAM)
    endpoint = f"tcp/127.0.0.1:{zport}"
    vehicle = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    copter = mavlink.MAVLink(None, srcSystem=2, srcComponent=1)
    parser = mavlink.MAVLink(None)
    got: queue.Queue[Telemetry] = queue.Queue()
    replies = []
    sent_roll: dict[int, float] = {}
    deadline = time.monotonic() + 40.0
    with (aura(["telemetry", "--mavlink", f"udpin:127.0.0.1:{udp}", "--listen", endpoint]) as tel,
          socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock):
        sock.bind(("127.0.0.1", 0))
        sock.setblocking(False)
        with zenoh_session(connect=[endpoint]) as session:
            wait_alive(session, "aura/health/telemetry", deadline)
            sub = session.declare_subscriber(
                "aura/telemetry/real", lambda s: got.put(decode(s.payload.to_bytes(), Telemetry)))

            def send(buf: bytes) -> None:
                sock.sendto(buf, ("127.0.0.1", udp))

            def drain() -> None:
                while True:
                    try:
                        data = sock.recv(4096)
                    except BlockingIOError:
                        return
                    for byte in data:
                        msg = parser.parse_char(bytes([byte]))
                        if msg is not None:
                            replies.append(msg)

            # A quadcopter is not a submarine; garbage, a bad CRC and an unknown message are not MAVLink.
            for _ in range(3):
                send(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_QUADROTOR, 3, 0, 0, 4, 3).pack(copter))
            rng = random.Random(3)
            for _ in range(5):
                send(bytes(rng.randrange(256) for _ in range(40)))
                bad = bytearray(mavlink.MAVLink_attitude_message(5, 0, 0, 0, 0, 0, 0).pack(vehicle))
                bad[-2] ^= 0x55
                send(bytes(bad))
                send(b"\xfd\x02\x00\x00\x07\x01\x01\x39\x30\x00\x01\x02\x00\x00")  # message id 12345
            # Then a submarine: heartbeats at 1 Hz, ATTITUDE at 20 Hz on its own clock; silent from 1.5 s
            # to 4.1 s (the service must say so within 3 s), then back.
            start = time.monotonic()
            step = 0
            while (elapsed := time.monotonic() - start) < 4.8:
                if not 1.5 <= elapsed < 4.1:
                    if step % 20 == 0:
                        send(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_SUBMARINE, 3, 209, 19, 4, 3)
                             .pack(vehicle))
                    ms = 1000 + step * 50
                    roll = 0.01 * (step % 100)
                    sent_roll[ms] = roll
                    send(mavlink.MAVLink_attitude_message(ms, roll, 0.0, 0.5, 0, 0, 0).pack(vehicle))
                step += 1
                drain()
                time.sleep(max(0.0, step * 0.05 - elapsed))
            time.sleep(0.3)
            drain()
            sub.undeclare()
        assert tel.poll() is None  # still up after all that
    log = (tmp_path / "telemetry.log").read_text()

    samples = []
    while not got.empty():
        samples.append(got.get_nowait())
    assert samples
    assert {(s.mode, s.armed) for s in samples} == {("MANUAL", True)}
    for s in samples:
        roll = s.values["roll"]
        assert roll.value == pytest.approx(sent_roll[round((s.t - roll.age) * 1000)], abs=1e-6)
    links = [s.link for s in samples]
    assert "silent" in links
    first_silent = links.index("silent")
    assert links[first_silent + 1:].count("ok") >= 5  # back, and publishing again
    assert all(a.t <= b.t for a, b in itertools.pairwise(samples))
    assert "back after" in log

    assert log.count("not a submarine") == 1
    assert log.count("corrupt MAVLink") == 1
    assert log.count("does not know") == 1
    # It joined as an onboard component and sent nothing that could move the vehicle.
    assert replies
    assert {m.get_type() for m in replies} <= SENT_TYPES
    assert {(m.get_srcSystem(), m.get_srcComponent()) for m in replies} == {(1, 191)}
    heartbeats = [m for m in replies if m.get_type() == "HEARTBEAT"]
    assert heartbeats and all(m.type == mavlink.MAV_TYPE_ONBOARD_CONTROLLER for m in heartbeats)
    commands = [m for m in replies if m.get_type() == "COMMAND_LONG"]
    assert commands and {m.command for m in commands} == {mavlink.MAV_CMD_SET_MESSAGE_INTERVAL}
    assert {(m.target_system, m.target_component) for m in commands} == {(1, 1)}
    asked = {round(m.param1) for m in commands}
    assert {mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, mavlink.MAVLINK_MSG_ID_ATTITUDE} <= asked
