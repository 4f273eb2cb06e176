"""`aura sim` and `aura telemetry` as real processes on loopback, watched by an outside Zenoh subscriber."""

import os
import queue
import signal
import socket
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import zenoh

from aura.common.schemas import Telemetry, decode
from aura.sim.config import SimSettings
from aura.sim.run import build
from aura.sim.simulation import Sample

pytestmark = pytest.mark.integration

ONSET = 5.0
DURATION = 12.0
SIM = SimSettings(frame="vectored_6dof", profile="transit", faults=["thruster_failure:thruster=1"], fault_at=ONSET,
                  seed=11, duration=DURATION, speed="6")  # fmt: skip


def reference(settings: SimSettings) -> dict[int, Sample]:
    """The same vehicle flown in this process: each control period's Sample by its time in ms."""
    link = build(settings).link
    out = {}
    for _ in range(round(settings.duration / link.sim.dt) if settings.duration else 0):
        link.step()
        assert link.last is not None
        out[round(link.last.t * 1000)] = link.last
    return out


def sim_flags(s: SimSettings, port: int) -> list[str]:
    flags = ["sim", "--mavlink", f"udpout:127.0.0.1:{port}", "--frame", str(s.frame), "--profile", s.profile,
             "--fault-at", str(s.fault_at), "--seed", str(s.seed), "--duration", str(s.duration), "--speed", s.speed]
    for fault in s.faults:
        flags += ["--fault", fault]
    return flags


def test_sim_and_telemetry_processes_carry_the_vehicle_onto_zenoh(
    tmp_path: Path, free_port: Callable[[int], int], aura: Any,
    wait_alive: Callable[[zenoh.Session, str, float], None], zenoh_session: Any,
) -> None:
    faulted = reference(SIM)
    nominal = reference(SimSettings(**{**{f: getattr(SIM, f) for f in SIM.__struct_fields__}, "faults": []}))
    # The fault changes the flight: the same vehicle, noise and pilot, another heading after the onset.
    late = [ms for ms in faulted if ms > (ONSET + 4) * 1000]
    assert max(abs(faulted[ms].measured.yaw - nominal[ms].measured.yaw) for ms in late) > 0.02
    assert all(faulted[ms].measured.yaw == nominal[ms].measured.yaw for ms in faulted if ms < ONSET * 1000)

    udp, zport = free_port(socket.SOCK_DGRAM), free_port(socket.SOCK_STREAM)
    endpoint = f"tcp/127.0.0.1:{zport}"
    got: queue.Queue[Telemetry] = queue.Queue()
    deadline = time.monotonic() + 60.0
    with aura(["telemetry", "--mavlink", f"udpin:127.0.0.1:{udp}", "--listen", endpoint], ) as tel:
        with zenoh_session(connect=[endpoint]) as session:
            wait_alive(session, "aura/health/telemetry", deadline)
            sub = session.declare_subscriber(
                "aura/telemetry/real", lambda s: got.put(decode(s.payload.to_bytes(), Telemetry)))
            with aura(sim_flags(SIM, udp)) as sim:
                samples: list[Telemetry] = []
                while not samples or samples[-1].t < DURATION - 0.5:
                    samples.append(got.get(timeout=max(0.1, deadline - time.monotonic())))
                assert sim.wait(timeout=max(1.0, deadline - time.monotonic())) == 0
                ended = time.monotonic()
            silent = got.get(timeout=10.0)
            while silent.link != "silent":
                silent = got.get(timeout=max(0.1, ended + 5.0 - time.monotonic()))
            said_silent = time.monotonic() - ended
            sub.undeclare()
        os.killpg(tel.pid, signal.SIGTERM)
        assert tel.wait(timeout=10) == 0
    log = (tmp_path / "telemetry.log").read_text()
    assert said_silent < 3.0, log
    assert "fell silent" in log

    assert {(s.mode, s.armed, s.frame) for s in samples} == {("ALT_HOLD", True, "vectored_6dof")}
    times = [round(s.t * 10) for s in samples]
    assert times == sorted(times) and len(set(times)) == len(times)
    assert len(samples) >= 0.9 * (samples[-1].t - samples[0].t) * 10

    def matches(s: Telemetry, ref: dict[int, Sample]) -> bool:
        roll, yaw = s.values["roll"], s.values["yaw"]
        at = ref.get(round((s.t - roll.age) * 1000))
        return at is not None and abs(at.measured.roll - roll.value) < 1e-5 and abs(
            at.measured.yaw - yaw.value) < 1e-5

    before = [s for s in samples if "roll" in s.values and s.t < ONSET]
    after = [s for s in samples if "roll" in s.values and s.t > ONSET + 4]
    assert before and after
    assert sum(matches(s, faulted) for s in before) >= 0.9 * len(before)
    assert sum(matches(s, faulted) for s in after) >= 0.9 * len(after)
    assert sum(matches(s, nominal) for s in after) <= 0.1 * len(after)  # it is the faulted vehicle

    # The outputs too: each published servo value is one the simulator really commanded about then.
    for s in after:
        servo = s.values["servo1"]
        seen = s.t - servo.age
        near = [round(faulted[ms].servo[0]) for ms in faulted if abs(ms / 1000 - seen) <= 0.2]
        assert servo.value in near
    # The stream request took: SERVO_OUTPUT_RAW came at 10 Hz, not ArduSub's default 1.7 Hz.
    assert max(s.values["servo1"].age for s in after) < 0.25
