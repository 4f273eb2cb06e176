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
from aura.common.schemas import Anomaly, Characterisation, Diagnosis, RootCause, SuspectedCause
from aura.common.service import stop_process_group
from aura.lab.fakes.samples import build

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
                now = time.time()
                if m.get_type() == "HEARTBEAT":
                    self.heartbeats.append((now, m.get_srcSystem(), m.get_srcComponent(), m.type))
                elif m.get_type() == "STATUSTEXT" and (whole := join(pending, m)) is not None:
                    self.texts.append((now, m.severity, whole))
        finally:
            conn.close()


def join(pending: dict[int, dict[int, str]], m: Any) -> str | None:
    """The whole text once its last chunk is in (a chunk shorter than 50 bytes, or an unchunked message)."""
    if m.id == 0:
        return str(m.text)
    pending.setdefault(m.id, {})[m.chunk_seq] = m.text
    if len(m.text) == 50:
        return None
    parts = pending.pop(m.id)
    assert sorted(parts) == list(range(len(parts))), f"a chunk of {m.id} was lost"
    return "".join(parts[i] for i in sorted(parts))


def mavproxy_texts(tlog: Path) -> list[tuple[float, str]]:
    """What MAVProxy's own log recorded: each STATUSTEXT, joined, with the wall time MAVProxy received its end."""
    from pymavlink import mavutil

    log = mavutil.mavlogfile(str(tlog))
    pending: dict[int, dict[int, str]] = {}
    out: list[tuple[float, str]] = []
    try:
        while (m := log.recv_match(type="STATUSTEXT")) is not None:
            if (whole := join(pending, m)) is not None:
                out.append((m._timestamp, whole))
    finally:
        log.close()
    return out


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
                sent.append(time.time())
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


@pytest.mark.timeout(600)
def test_every_anomaly_and_diagnosis_of_the_demo_reaches_both_ground_stations_within_a_second(
    tmp_path: Path, free_port: Any, zenoh_session: Any, wait_for: Any,
) -> None:
    from aura.common.cli import Session
    from aura.common.keys import Keys
    from aura.common.schemas import decode
    from aura.demo import DIVES, run_demo
    from aura.services.gcs_bridge.statustext import Notices, ascii_text

    udp1, udp2, port = free_port(socket.SOCK_DGRAM), free_port(socket.SOCK_DGRAM), free_port()
    gcs = GroundStation(udp1)
    listener = threading.Thread(target=gcs.run, daemon=True)
    listener.start()
    mavproxy_out = tmp_path / "mavproxy.out"
    with mavproxy_out.open("wb") as out:
        mavproxy = _mavproxy(udp2, tmp_path, out)
    keys = Keys()
    types = {keys.anomaly: Anomaly, keys.characterisation: Characterisation, keys.diagnosis: Diagnosis}
    seen: list[tuple[float, Any]] = []  # (wall time, payload) as they came on the bus

    def on_sample(sample: Any) -> None:
        seen.append((time.time(), decode(sample.payload.to_bytes(), types[str(sample.key_expr)])))

    try:
        wait_for(lambda: b"Waiting for heartbeat" in mavproxy_out.read_bytes(), "MAVProxy to listen")
        with zenoh_session(listen=[f"tcp/127.0.0.1:{port}"]) as z, \
                z.declare_subscriber(keys.anomaly, on_sample), \
                z.declare_subscriber(keys.characterisation, on_sample), \
                z.declare_subscriber(keys.diagnosis, on_sample):
            (tmp_path / "demo").mkdir()
            results = run_demo(tmp_path / "demo", dives=DIVES, speed=4.0, timeout=120.0,
                               gcs=[f"udpout:127.0.0.1:{udp1}", f"udpout:127.0.0.1:{udp2}"],
                               session=Session(connect=[f"tcp/127.0.0.1:{port}"]))
            time.sleep(1.5)  # the last diagnosis's texts are on their way
        assert all(r.ack is not None for r in results)
        notices = Notices()
        expected: list[tuple[float, str]] = []
        for at, payload in sorted(seen, key=lambda item: item[0]):
            said = (notices.anomaly(payload) if isinstance(payload, Anomaly) else
                    notices.characterisation(payload) if isinstance(payload, Characterisation) else
                    notices.diagnosis(payload))
            if said is not None:
                text = ascii_text(said.text)
                expected.append((at, text if len(text) < 200 else text[:196].rstrip() + "..."))
        kinds = [type(p).__name__ for _, p in seen]
        assert kinds.count("Anomaly") >= 2 and kinds.count("Diagnosis") >= 2, kinds

        def latencies(received: list[tuple[float, str]], who: str) -> list[float]:
            left = list(received)
            out: list[float] = []
            for at, text in expected:
                match = next((r for r in left if r[1] == text), None)
                assert match is not None, f"{who} never got {text!r}; it got {[t for _, t in received]}"
                left.remove(match)
                out.append(match[0] - at)
            return out

        stop_process_group(mavproxy)  # its log is whole once it stops
        to_gcs = latencies([(t, x) for t, _, x in gcs.texts], "the pymavlink ground station")
        to_mavproxy = latencies(mavproxy_texts(tmp_path / "mavproxy.tlog"), "MAVProxy")
        printed = mavproxy_out.read_text()
        assert all(f"AP: {text}" in printed for _, text in expected)
        print(f"demo: {len(expected)} texts ({kinds.count('Anomaly')} anomalies, {kinds.count('Characterisation')} "
              f"characterisations, {len({p.session for _, p in seen if isinstance(p, Diagnosis)})} diagnoses); "
              f"bus to pymavlink max {max(to_gcs):.3f} s, to MAVProxy max {max(to_mavproxy):.3f} s; "
              f"turns {[r.turns for r in results]}")
        assert max(to_gcs) < 1.0 and max(to_mavproxy) < 1.0
    finally:
        gcs.stop.set()
        listener.join(timeout=5.0)
        stop_process_group(mavproxy)
