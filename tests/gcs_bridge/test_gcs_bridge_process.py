"""`aura gcs-bridge` as a real process: payloads on Zenoh in, MAVLink 2 over loopback UDP out, to a pymavlink
ground station written here and to MAVProxy, a ground station from PyPI that no one here wrote."""

import itertools
import os
import shutil
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

from aura.common.bus import open_bus
from aura.common.samples import build
from aura.common.schemas import Characterisation, Diagnosis, RootCause, SuspectedCause
from aura.common.service import stop_process_group

pytestmark = [pytest.mark.integration, pytest.mark.slow]


@dataclass
class GroundStation:
    """A pymavlink ground station on udpin: heartbeats and STATUSTEXTs as they arrive, chunks joined by id."""

    port: int
    heartbeats: list[tuple[float, int, int, int]] = field(default_factory=list)  # (time, system, component, type)
    texts: list[tuple[float, int, str]] = field(default_factory=list)  # (time the text was whole, severity, text)
    stop: threading.Event = field(default_factory=threading.Event)

    def run(self) -> None:
        os.environ["MAVLINK20"] = "1"
        from pymavlink import mavutil

        conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{self.port}", dialect="ardupilotmega")
        pending: dict[int, dict[int, str]] = {}
        try:
            while not self.stop.is_set():
                m = conn.recv_match(blocking=True, timeout=0.1)
                if m is None:
                    continue
                now = time.monotonic()
                if m.get_type() == "HEARTBEAT":
                    self.heartbeats.append((now, m.get_srcSystem(), m.get_srcComponent(), m.type))
                elif m.get_type() == "STATUSTEXT":
                    if m.id == 0:
                        self.texts.append((now, m.severity, m.text))
                        continue
                    pending.setdefault(m.id, {})[m.chunk_seq] = m.text
                    if len(m.text) < 50:
                        parts = pending.pop(m.id)
                        assert sorted(parts) == list(range(len(parts))), f"a chunk of {m.id} was lost"
                        self.texts.append((now, m.severity, "".join(parts[i] for i in sorted(parts))))
        finally:
            conn.close()


def _mavproxy(port: int, cwd: Path, out: Any) -> subprocess.Popen[bytes]:
    exe = shutil.which("mavproxy.py") or str(Path(sys.executable).parent / "mavproxy.py")
    return subprocess.Popen([sys.executable, exe, f"--master=udpin:127.0.0.1:{port}", "--daemon",
                             "--non-interactive", f"--logfile={cwd / 'mavproxy.tlog'}"], cwd=cwd, stdout=out,
                            stderr=subprocess.STDOUT, start_new_session=True)


def test_anomaly_suspicion_and_diagnosis_reach_pymavlink_and_mavproxy_within_a_second(
    tmp_path: Path, free_port: Any, bus_root: str, peer: Any, aura: Any, wait_for: Any, wait_serving: Any,
) -> None:
    port, udp1, udp2 = free_port(), free_port(socket.SOCK_DGRAM), free_port(socket.SOCK_DGRAM)
    log, mavproxy_out = tmp_path / "gcs_bridge.log", tmp_path / "mavproxy.out"
    gcs = GroundStation(udp1)
    listener = threading.Thread(target=gcs.run, daemon=True)
    listener.start()
    with mavproxy_out.open("wb") as out:
        mavproxy = _mavproxy(udp2, tmp_path, out)
    try:
        wait_for(lambda: b"Waiting for heartbeat" in mavproxy_out.read_bytes(), "MAVProxy to listen")
        with aura(["gcs-bridge", "--listen", f"tcp/127.0.0.1:{port}", "--mavlink", f"udpout:127.0.0.1:{udp1}",
                   "--mavlink", f"udpout:127.0.0.1:{udp2}", "--log-level", "DEBUG"],
                  env={"AURA_BUS__ROOT": bus_root}, log=log, clean=False) as proc, \
                open_bus(peer(bus_root, port), "agent_b") as bus:
            wait_serving(bus, proc, log, "gcs_bridge")
            wait_for(lambda: len(gcs.heartbeats) >= 3, "three heartbeats")
            anomaly = build([("vn", 0.7, 0.4, 0.9), ("ve", 0.0, 0.1, 0.1)], anomaly_id="rov1-a7")
            characterisation = Characterisation(
                anomaly=anomaly, text="t", backend="rules", check="tether_tension",
                suspected=SuspectedCause(label="tether_snag", confidence=0.8))
            cause = ("the tether caught on a rock astern and pulled the vehicle back; freed by the pilot, who "
                     "flew back along it")
            diagnosis = Diagnosis(session="rov1-a7", anomaly=anomaly, turns=2,
                                  root_cause=RootCause(label="tether_snag", text=cause))
            sent: list[float] = []
            for key, payload in ((bus.keys.anomaly, anomaly), (bus.keys.characterisation, characterisation),
                                 (bus.keys.diagnosis, diagnosis), (bus.keys.diagnosis, diagnosis)):
                sent.append(time.monotonic())
                bus.put(key, payload)
            wait_for(lambda: len(gcs.texts) >= 3, "three texts at the pymavlink ground station")
            wait_for(lambda: mavproxy_out.read_bytes().count(b"AP: AURA:") >= 3, "three texts at MAVProxy")
            time.sleep(0.5)  # a resent diagnosis would come now

        expected = {  # text: (severity, when it was published); Zenoh keeps no order across keys
            "AURA: anomaly rov1-a7: vehicle unlike its twin in north speed 90%, east speed 10%": (4, sent[0]),
            "AURA: suspects tether_snag (80%); check tether_tension": (5, sent[1]),
            f"AURA: confirmed tether_snag after 2 turns: {cause}": (5, sent[2]),
        }
        texts = [t for _, _, t in gcs.texts]
        assert sorted(texts) == sorted(expected)
        assert all(severity == expected[text][0] for _, severity, text in gcs.texts)
        latency = [got - expected[text][1] for got, _, text in gcs.texts]
        print(f"bus to pymavlink ground station, s: {', '.join(f'{x:.3f}' for x in latency)}")
        assert max(latency) < 1.0
        stamps = [t for t, system, component, kind in gcs.heartbeats if (system, component, kind) == (1, 192, 18)]
        assert len(stamps) == len(gcs.heartbeats) >= 3
        gaps = [b - a for a, b in itertools.pairwise(stamps)]
        assert all(0.7 < g < 1.3 for g in gaps), gaps  # 1 Hz
        printed = mavproxy_out.read_text()
        assert "Detected vehicle 1:192" in printed
        for text in texts:
            assert f"AP: {text}" in printed, printed
        assert printed.count("AP: AURA:") == 3  # the resent diagnosis is said once
    finally:
        gcs.stop.set()
        listener.join(timeout=5.0)
        stop_process_group(mavproxy)
