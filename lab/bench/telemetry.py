"""`aura bench telemetry`: the vehicle side's figures.

``messages_per_s``        a .tlog replayed at --replay-speed max through the telemetry service's reading,
                          assembling and encoding, on one core (target: at least 5,000)
``sim_real_time_factor``  `aura sim --speed max` for the 6-thruster frame, MAVLink out on UDP (target: 50x)
``latency_p99_ms``        from the MAVLink message that completes a sample (it reaches the publish tick) leaving
                          a simulated vehicle's socket, through an `aura telemetry` process, to an outside Zenoh
                          subscriber, all on loopback (target: p99 under 5 ms)
``baseline_udp_hop_p99_ms`` one plain UDP datagram between two processes of the same host: on a shared,
                          loaded host the tail of both is how long a woken process waits for a core

The log is ../shared/data/ardusub/small.tlog (real ArduSub) when it is there, else one recorded here
from the simulator.
"""

import contextlib
import json
import math
import os
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Literal, TypedDict

import numpy as np
from rich.console import Console
from rich.progress import Progress

from aura.common.bus import free_port
from aura.common.schemas import Telemetry, decode, encode
from aura.common.service import stop_process_group
from aura.sim.config import SimSettings

REAL_LOG = Path("/work/shared/data/ardusub/small.tlog")
_console = Console(stderr=True)  # progress on stderr: stdout carries the --json object


def _record_log(path: Path, seconds: float, seed: int) -> None:
    """A .tlog of the simulator as a ground station records it: 8-byte big-endian µs stamp, then the packet."""
    from aura.sim.run import build

    link = build(SimSettings(frame="vectored_6dof", seed=seed, nominal_vehicle=True)).link
    for msg_id in list(link.intervals):
        link.intervals[msg_id] = 0.05  # ATTITUDE-like rates for every stream: a busy log
    with path.open("wb") as out:
        for _ in range(round(seconds / link.sim.dt)):
            stamp = int((1.7e9 + link.sim.t) * 1e6)
            for msg in link.step():
                out.write(struct.pack(">Q", stamp) + link.encode(msg))


class IngestFigures(TypedDict):
    messages_per_s: float
    ingest_messages: int
    ingest_samples: int


class LatencyFigures(TypedDict):
    latency_p50_ms: float
    latency_p99_ms: float
    latency_max_ms: float
    latency_samples: int


class TelemetryFigures(IngestFigures, LatencyFigures):
    """What `aura bench telemetry` measures (see the module's docstring)."""

    ingest_log: str
    sim_real_time_factor: float
    sim_real_time_factor_heavy: float
    baseline_udp_hop_p99_ms: float
    load_average_1min: float
    cpu_count: int | None
    targets: dict[str, str]


def ingest(log: Path, limit: int | None) -> IngestFigures:
    """Read, assemble and encode a log at full speed in this one thread: messages per second."""
    from aura.services.telemetry.assembler import Assembler
    from aura.services.telemetry.config import TelemetrySettings
    from aura.services.telemetry.service import open_link

    settings = TelemetrySettings(mavlink=str(log), replay_speed="max")
    conn = open_link(settings)
    asm = Assembler(settings)
    n = samples = 0
    start = time.perf_counter()
    try:
        while limit is None or n < limit:
            msg = conn.recv_match()
            if msg is None:
                break
            n += 1
            wall = msg._timestamp
            asm.update_link(wall)
            asm.feed(msg, wall)
            for sample in asm.samples():
                encode(sample)
                samples += 1
    finally:
        conn.close()
    elapsed = time.perf_counter() - start
    return {"messages_per_s": n / elapsed, "ingest_messages": n, "ingest_samples": samples}


def sim_speed(frame: Literal["vectored", "vectored_6dof"], seconds: float, seed: int) -> float:
    """`aura sim --speed max`: vehicle seconds per wall second, with every message sent on UDP."""
    from aura.sim.run import serve

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sink:
        sink.bind(("127.0.0.1", 0))
        port = sink.getsockname()[1]
        settings = SimSettings(mavlink=f"udpout:127.0.0.1:{port}", frame=frame, seed=seed, duration=seconds,
                               speed="max", profile="mission")  # fmt: skip
        stats = serve(settings, threading.Event())
    return stats.real_time_factor


@contextlib.contextmanager
def _telemetry_process(udp: int, endpoint: str) -> Iterator[subprocess.Popen[bytes]]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("AURA_")}
    with tempfile.TemporaryDirectory() as cwd:
        proc = subprocess.Popen(
            [sys.executable, "-m", "aura", "telemetry", "--mavlink", f"udpin:127.0.0.1:{udp}", "--listen", endpoint,
             "--log-level", "WARNING"], cwd=cwd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            start_new_session=True)  # fmt: skip
        try:
            yield proc
        finally:
            stop_process_group(proc)


def subscribe(endpoint: str, out_path: str, seconds: float) -> None:
    """The outside subscriber (run in its own process): arrival time (monotonic) and t of each sample."""
    import zenoh

    conf = zenoh.Config()
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    arrivals: list[tuple[float, bytes]] = []
    with zenoh.open(conf) as session:
        up = threading.Event()
        tokens = session.liveliness().declare_subscriber(
            "aura/health/telemetry", lambda s: up.set() if s.kind == zenoh.SampleKind.PUT else None, history=True)
        if not up.wait(30.0):
            raise SystemExit("aura telemetry did not come up within 30 s")
        tokens.undeclare()  # type: ignore[no-untyped-call]
        sub = session.declare_subscriber(
            "aura/telemetry/real", lambda s: arrivals.append((time.monotonic(), s.payload.to_bytes())))
        print("ready", flush=True)
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline and sys.stdin.readline():
            pass  # the bench closes our stdin when it is done
        sub.undeclare()  # type: ignore[no-untyped-call]
    with open(out_path, "w", encoding="utf-8") as out:
        for arrived, payload in arrivals:
            sample = decode(payload, Telemetry)
            out.write(json.dumps([arrived, sample.t, sample.link]) + "\n")


def latency(vehicle_seconds: float, speed: float, seed: int) -> LatencyFigures:
    """A simulated vehicle on a UDP socket → `aura telemetry` (a process) → Zenoh → a subscriber process.

    Both ends stamp with the same monotonic clock (CLOCK_MONOTONIC, shared by the processes of a host).
    """
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    from aura.sim.run import build

    udp, zport = free_port(socket.SOCK_DGRAM), free_port()
    endpoint = f"tcp/127.0.0.1:{zport}"
    sent: dict[int, float] = {}  # tick number (t * rate) → when the message that passed it left
    link = build(SimSettings(frame="vectored", seed=seed, profile="mission")).link
    parser = mavlink.MAVLink(None)
    rate = 10.0
    with (tempfile.TemporaryDirectory() as tmp, _telemetry_process(udp, endpoint),
          socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock):
        arrivals = Path(tmp) / "arrivals.jsonl"
        code = f"from aura.lab.bench.telemetry import subscribe; subscribe({endpoint!r}, {str(arrivals)!r}, 600.0)"
        with subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                              text=True) as listener:
            assert listener.stdin is not None
            assert listener.stdout is not None
            if listener.stdout.readline().strip() != "ready":
                raise RuntimeError("the outside subscriber did not start")
            sock.bind(("127.0.0.1", 0))
            sock.setblocking(False)
            last_tick = -1
            wall0 = time.monotonic()
            steps = round(vehicle_seconds / link.sim.dt)
            with Progress(console=_console, transient=True) as progress:
                task = progress.add_task("latency: vehicle → telemetry → Zenoh", total=steps)
                for i in range(steps):
                    with contextlib.suppress(BlockingIOError):
                        while True:
                            for msg in parser.parse_buffer(sock.recv(4096)) or ():
                                link.handle(msg)
                    for msg in link.step():
                        sock.sendto(link.encode(msg), ("127.0.0.1", udp))
                        boot_ms = getattr(msg, "time_boot_ms", None)
                        # the telemetry publishes a tick's sample once the vehicle's clock has passed it
                        if boot_ms is not None and (tick := math.ceil(boot_ms * rate / 1000) - 1) > last_tick:
                            now = time.monotonic()
                            for k in range(last_tick + 1, tick + 1):
                                sent[k] = now
                            last_tick = tick
                    ahead = wall0 + link.sim.t / speed - time.monotonic()
                    if ahead > 0:
                        time.sleep(ahead)
                    if i % 50 == 0:
                        progress.update(task, completed=i)
            time.sleep(0.5)
            listener.stdin.close()
            listener.wait(timeout=30)
        rows = [json.loads(line) for line in arrivals.read_text(encoding="utf-8").splitlines()]
    delays = [(arrived - sent[round(t * rate)]) * 1000.0 for arrived, t, link_state in rows
              if link_state == "ok" and round(t * rate) in sent]
    if not delays:
        raise RuntimeError("no sample reached the subscriber")
    arr = np.asarray(delays[5:] or delays)  # the first few wait for the session's routes to settle
    return {"latency_p50_ms": float(np.percentile(arr, 50)), "latency_p99_ms": float(np.percentile(arr, 99)),
            "latency_max_ms": float(arr.max()), "latency_samples": len(arr)}  # fmt: skip


def udp_echo(out_path: str) -> None:
    """The baseline's receiver (run in its own process): when each datagram arrived, and its send stamp."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        sock.settimeout(30.0)
        print(sock.getsockname()[1], flush=True)
        rows = []
        while (data := sock.recv(64)) != b"end":
            rows.append((time.monotonic(), float(data)))
    Path(out_path).write_text(json.dumps(rows), encoding="utf-8")


def udp_baseline(n: int, period: float) -> float:
    """p99 (ms) of one plain UDP hop between two processes of this host: the floor under the latency tail."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "hops.json"
        code = f"from aura.lab.bench.telemetry import udp_echo; udp_echo({str(out)!r})"
        with (subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True) as echo,
              socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock):
            assert echo.stdout is not None
            port = int(echo.stdout.readline())
            for _ in range(n):
                sock.sendto(repr(time.monotonic()).encode(), ("127.0.0.1", port))
                time.sleep(period)
            sock.sendto(b"end", ("127.0.0.1", port))
            echo.wait(timeout=30)
        hops = [(arrived - stamp) * 1000.0 for arrived, stamp in json.loads(out.read_text(encoding="utf-8"))]
    return float(np.percentile(hops, 99))


def run(quick: bool, seed: int) -> TelemetryFigures:
    with tempfile.TemporaryDirectory() as tmp:
        log = REAL_LOG
        if not log.is_file():
            log = Path(tmp) / "sim.tlog"
            _record_log(log, 20.0 if quick else 120.0, seed)
        ingest_log = "ardusub small.tlog (real)" if log == REAL_LOG else "recorded from aura sim"
        ingested = ingest(log, 5000 if quick else None)
    seconds = 10.0 if quick else 120.0
    sim_rtf = sim_speed("vectored", seconds, seed)
    sim_rtf_heavy = sim_speed("vectored_6dof", seconds, seed)
    # Ten times real time: 100 samples a second, every one of them timed.
    timed = latency(20.0 if quick else 300.0, 10.0, seed)
    return {
        "ingest_log": ingest_log,
        **ingested,
        "sim_real_time_factor": sim_rtf,
        "sim_real_time_factor_heavy": sim_rtf_heavy,
        **timed,
        # The host is shared: a latency tail mostly measures how long a runnable process waits for a core.
        "baseline_udp_hop_p99_ms": udp_baseline(200 if quick else 1000, 0.01),
        "load_average_1min": os.getloadavg()[0],
        "cpu_count": os.cpu_count(),
        "targets": {"messages_per_s": ">= 5000", "sim_real_time_factor": ">= 50", "latency_p99_ms": "< 5"},
    }
