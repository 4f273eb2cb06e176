"""`aura bench reliability`: the fault-injection battery, in one run on loopback.

Every service runs as its own process under `aura up`'s supervisor, meeting at a router it also supervises;
a simulated BlueROV2 speaks MAVLink over UDP; a scripted pilot answers the dialogs. During each dive one service
is killed with SIGKILL at each phase (before the fault, at the anomaly, mid-dialog, right after the
confirmation, during distillation; the services rotate so that over six dives each is killed at each phase
once) and the router is killed once. Then every key gets malformed payloads, and a soak flies a fault-free
mission at 50 Hz telemetry while CRC-valid garbage MAVLink reaches the telemetry service and a flood loads the
bus. It reports what was tried and:

- ``lost_anomalies``: anomalies published that no agent turn brought into a session by the end;
- ``lost_operator_turns``: operator turns sent that agent_b's session history does not hold;
- ``lost_diagnoses``: sessions the pilot concluded whose diagnosis memory never acknowledged as stored;
- ``crashed_services``: exits the battery did not cause; ``tracebacks``: in the services' logs;
- ``rss_growth_mb_per_h``: the fastest-growing service's resident memory over the soak, per hour of vehicle time;
- ``recovery_s_p95``: from a kill to the service back and serving, as the operator would find it: its liveliness
  token back, and for telemetry and the twin their samples flowing again, for memory a search answered from its
  store (for the router: every service's token back). ``token_s`` in ``tried`` is the token alone.
"""

import contextlib
import os
import random
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import zlib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypedDict

import msgspec
import zenoh

from aura.common.bus import Bus, Inbox, Message, free_port, open_bus
from aura.common.config import BusConfig
from aura.common.schemas import (
    Anomaly,
    DiagnosisAck,
    DialogTurn,
    PayloadError,
    SearchQuery,
    SearchResult,
    Telemetry,
    decode,
)
from aura.common.taxonomy import Taxonomy, load_taxonomy

HOST = ("memory", "agent-a", "agent-b")
EDGE = ("telemetry", "twin", "detector")
SERVICES = (*EDGE, *HOST)
HEALTH = {"agent-a": "agent_a", "agent-b": "agent_b"}
PHASES = ("before_fault", "at_anomaly", "mid_dialog", "after_confirmation", "during_distillation")
ROUTER = "router"
CLOCK_STEP_S = 5.0  # the most the vehicle's clock may move between two samples the battery hears
# Services whose token alone does not say they serve: telemetry and the twin publish samples, memory answers from
# its store (its token is declared before the store opens); the others declare theirs once subscribed and loaded.
SERVING = ("telemetry", "twin", "memory")
EARLY_S = 1.0
WARM_AFTER_STORED_S = 10.0  # an anomaly whose onset leads the fault's by more than this is a false alarm to the pilot


@dataclass(frozen=True)
class Plan:
    dives: int
    soak_s: float  # vehicle seconds of fault-free mission at 50 Hz
    malformed_per_key: int
    garbage_frames: int
    speed: float = 4.0
    soak_speed: float = 10.0
    dive_timeout_s: float = 150.0


FULL = Plan(dives=6, soak_s=1800.0, malformed_per_key=10_000, garbage_frames=5_000)
QUICK = Plan(dives=1, soak_s=120.0, malformed_per_key=300, garbage_frames=300)


# --- malformed payloads -----------------------------------------------------------------------------------


def malformed(rng: random.Random, schema: str, count: int) -> Iterator[bytes]:
    """Payloads no reader should accept, of the kinds a broken or hostile publisher sends."""
    valid_head = msgspec.msgpack.encode({"schema": schema, "vehicle": "rov1", "t": 1.0, "seq": 1})
    kinds = (
        lambda: rng.randbytes(rng.randint(0, 512)),  # noise
        lambda: valid_head[: rng.randint(1, len(valid_head) - 1)],  # truncated
        lambda: msgspec.msgpack.encode({"schema": "aura.nothing/9", "t": 1.0}),  # another schema
        lambda: msgspec.msgpack.encode({"schema": schema.split("/", maxsplit=1)[0] + "/7", "t": 1.0}),  # another major
        lambda: msgspec.msgpack.encode({"schema": schema, "t": "soon", "vehicle": 5, "session": None}),  # types
        lambda: msgspec.msgpack.encode({"schema": schema, "t": float("nan"), "session": "s", "id": "x"}),  # NaN
        lambda: msgspec.msgpack.encode([schema, 1, 2, 3]),  # not a map
        lambda: zlib.compress(rng.randbytes(256)),  # compressed noise
        lambda: zlib.compress(b"\x00" * (32 * 1024 * 1024), 9),  # a bomb
    )
    bomb = kinds[-1]()
    for i in range(count):
        kind = i % len(kinds)
        yield bomb if kind == len(kinds) - 1 else kinds[kind]()


def garbage_mavlink(rng: random.Random, count: int) -> Iterator[bytes]:
    """CRC-valid MAVLink 2 frames with implausible values, a clock that jumps, and another system's heartbeats."""
    from pymavlink.dialects.v20 import ardupilotmega as mav

    link = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    link.robust_parsing = True
    other = mav.MAVLink(None, srcSystem=42, srcComponent=1)
    for i in range(count):
        kind = i % 4
        if kind == 0:
            msg = link.attitude_encode(rng.randint(0, 2**32 - 1), 1e38, -1e38, float("nan"), 1e30, 0.0, 0.0)
            yield msg.pack(link)
        elif kind == 1:
            msg = link.global_position_int_encode(rng.choice([3_400_000_000, 5]), 0, 0, 0, -2**31, 32767, -32768, 0,
                                                  65535)
            yield msg.pack(link)
        elif kind == 2:
            msg = other.heartbeat_encode(mav.MAV_TYPE_SUBMARINE, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 19, 4)
            yield msg.pack(other)
        else:
            msg = link.servo_output_raw_encode(rng.randint(0, 2**32 - 1), 0, *([65535] * 8))
            yield msg.pack(link)


# --- the services -------------------------------------------------------------------------------------------


def write_config(workdir: Path, rate: float | None = None) -> Path:
    from aura.demo import write_config as demo_config

    path = demo_config(workdir, "rules")
    # a diagnosis resent soon after memory comes back: the battery counts seconds to recovery
    text = path.read_text().replace("[agent_b]\n", "[agent_b]\nresend_initial = 0.5\nresend_max = 2.0\n")
    if rate is not None:
        text += f"\n[telemetry]\nrate = {rate}\nstream_rate = {rate}\n"
        path = workdir / f"aura-{rate:g}hz.toml"
    path.write_text(text)
    return path


@dataclass
class Kill:
    service: str
    phase: str
    at: float  # monotonic
    recovered_s: float | None = None  # back and serving
    token_s: float | None = None  # its liveliness token back
    gone: bool = False  # its token was seen missing since


@dataclass
class Results:
    anomalies: dict[str, Anomaly] = field(default_factory=dict)
    accounted: set[str] = field(default_factory=set)
    agent_turns: set[tuple[str, int]] = field(default_factory=set)
    sent: dict[str, list[DialogTurn]] = field(default_factory=dict)
    concluded: set[str] = field(default_factory=set)
    acked: set[str] = field(default_factory=set)
    kills: list[Kill] = field(default_factory=list)
    router_kills: list[Kill] = field(default_factory=list)
    alive: set[str] = field(default_factory=set)
    dives: list[dict[str, Any]] = field(default_factory=list)
    tried: dict[str, Any] = field(default_factory=dict)


class LostFigures(TypedDict):
    """What the battery tried (`tried`: each dive, the kills, and the flood's, soak's and load's own figures),
    and what was lost or crashed on the way."""

    tried: dict[str, Any]
    anomalies: int
    sessions_concluded: int
    operator_turns: int
    lost_anomalies: int
    lost_operator_turns: int
    lost_diagnoses: int
    crashed_services: int
    tracebacks: int
    rss_growth_mb_per_h: float | None
    recovery_s_p50: float | None
    recovery_s_p95: float | None
    unrecovered: int


class BatteryFigures(LostFigures):
    seconds: float


class ReliabilityFigures(BatteryFigures):
    """What `aura bench reliability` measures, and where the services' logs were kept."""

    logs: str


def _percentile(values: Sequence[float], q: float) -> float | None:
    if not values:
        return None
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, max(0, round(q * (len(ordered) - 1))))]


def rss_mb(pid: int) -> float | None:
    with contextlib.suppress(OSError):
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return None


class Battery:
    def __init__(self, workdir: Path, plan: Plan, seed: int) -> None:
        self.workdir = workdir
        self.plan = plan
        self.rng = random.Random(seed)
        self.log = workdir / "services.log"
        self.config = write_config(workdir)
        self.hub = f"tcp/127.0.0.1:{free_port()}"
        self.taxonomy: Taxonomy = load_taxonomy()
        self.results = Results()
        self.inbox = Inbox(capacity=100_000)
        self.vehicle_t = 0.0
        self._supervisors: list[Any] = []
        self._killed: dict[str, int] = {}
        self._next_ask = 0.0
        self._restarts = 0  # every exit the supervisors saw, the battery's kills included
        self._rss: float | None = None
        self._spares: list[Any] = []  # every supervisor's (aura.standby.Spares): its promotions counted

    # --- processes ------------------------------------------------------------------------------------

    @contextlib.contextmanager
    def supervised(self, commands: dict[str, list[str]]) -> Iterator[Any]:
        from aura.standby import Spares, popen
        from aura.up import RestartPolicy, Supervisor

        def start(argv: Sequence[str], standby: bool) -> "subprocess.Popen[bytes]":
            with self.log.open("ab") as out:
                return popen(argv, standby, process_group=0, stdout=out, stderr=subprocess.STDOUT)

        # as `aura up --standby` runs them: each service with a warm spare
        spares = Spares(start)
        self._spares.append(spares)
        # restarted at once: the battery measures how fast a service catches up, not the backoff
        supervisor = Supervisor(commands, policy=RestartPolicy(initial=0.2, maximum=1.0, stable_after=3.0),
                                stop_timeout=5.0, kill_timeout=2.0, spawn=spares, last=(ROUTER,))
        stop = threading.Event()
        thread = threading.Thread(target=supervisor.run, args=(stop,), daemon=True)
        thread.start()
        self._supervisors.append(supervisor)
        try:
            yield supervisor
        finally:
            stop.set()
            thread.join(timeout=20.0)
            spares.close()
            self._supervisors.remove(supervisor)
            self._restarts += sum(state.restarts for state in supervisor.plan.states.values())

    def child(self, name: str) -> Any:
        for supervisor in self._supervisors:
            if name in supervisor.children:
                return supervisor.children[name]
        return None

    def kill(self, name: str, phase: str) -> None:
        proc = self.child(name)
        if proc is None:
            return
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        self._killed[name] = self._killed.get(name, 0) + 1
        kill = Kill(name, phase, time.monotonic())
        if name == ROUTER:
            self.results.alive.clear()  # every token passed through it: each must come back
            self.results.router_kills.append(kill)
        else:
            self.results.alive.discard(HEALTH.get(name, name))
            self.results.kills.append(kill)

    # --- what the bus says --------------------------------------------------------------------------

    def follow(self, bus: Bus, wait: float, pilots: dict[str, Any], dive: "DiveState | None" = None) -> None:
        message = self.inbox.get(timeout=wait)
        while message is not None:
            with contextlib.suppress(PayloadError):  # the battery's own malformed payloads echo back here
                self.handle(bus, message, pilots, dive)
            message = self.inbox.get(timeout=0)
        if not self.all_recovered() and time.monotonic() >= self._next_ask:
            # the tokens present now, asked of the router: a liveliness event can go missing across its restart
            self._next_ask = time.monotonic() + 0.25
            self.recoveries(bus, bus.alive(timeout=0.5))

    def handle(self, bus: Bus, m: Message, pilots: dict[str, Any], dive: "DiveState | None") -> None:
        r = self.results
        if m.tag == "health":
            name = m.key.rsplit("/", 1)[-1]
            if m.payload == b"up":
                r.alive.add(name)
            else:
                r.alive.discard(name)
        elif m.tag in ("telemetry", "twin"):
            self.serving("telemetry" if m.tag == "telemetry" else "twin")
            if m.tag == "twin":
                return
            t = decode(m.payload, Telemetry).t
            # the vehicle's clock as the simulator keeps it: the garbage frames' jumps are not time passing
            if self.vehicle_t == 0.0 or 0.0 <= t - self.vehicle_t <= CLOCK_STEP_S:
                self.vehicle_t = max(self.vehicle_t, t)
        elif m.tag == "anomaly":
            anomaly = decode(m.payload, Anomaly)
            if anomaly.id not in r.anomalies:
                r.anomalies[anomaly.id] = anomaly
                if dive is not None:
                    dive.on_anomaly(anomaly)
        elif m.tag == "ack":
            ack = decode(m.payload, DiagnosisAck)
            if ack.stored:
                r.acked.add(ack.session)
        elif m.tag == "diagnosis" and dive is not None:
            dive.on_diagnosis()
        elif m.tag == "turn":
            turn = decode(m.payload, DialogTurn)
            r.accounted.update(turn.anomalies)
            if (turn.session, turn.turn) in r.agent_turns:
                return  # heard again (a cache replayed after a router restart)
            r.agent_turns.add((turn.session, turn.turn))
            self.answer(bus, turn, pilots, dive)

    def answer(self, bus: Bus, turn: DialogTurn, pilots: dict[str, Any], dive: "DiveState | None") -> None:
        from aura.demo import false_alarm_answer
        from aura.lab.evaluation import ScriptedOperator

        if turn.session in self.results.concluded:
            return  # the pilot said the last word: what the agent says now needs no answer
        if turn.session not in pilots:
            early = dive is None or any(a.onset_t < dive.fault_at - EARLY_S for a in self.session_anomalies(turn))
            pilots[turn.session] = false_alarm_answer if early else ScriptedOperator(
                dive.truth if dive else "false_alarm", self.taxonomy, vehicle=turn.vehicle).respond
        reply = pilots[turn.session](turn)
        if dive is not None and turn.session == dive.session_of_fault():
            dive.on_agent_turn()
        if reply is None:
            return
        self.results.sent.setdefault(turn.session, []).append(reply)
        bus.put(bus.keys.dialog_operator(turn.session), reply)
        if reply.kind in ("confirm", "false_alarm"):
            self.results.concluded.add(turn.session)
            if dive is not None and turn.session == dive.session_of_fault():
                dive.on_confirmed()

    def session_anomalies(self, turn: DialogTurn) -> list[Anomaly]:
        return [self.results.anomalies[a] for a in turn.anomalies if a in self.results.anomalies]

    def serving(self, service: str) -> None:
        """``service`` was seen doing its work: a kill whose token is back is recovered."""
        now = time.monotonic()
        for kill in self.results.kills:
            if kill.service == service and kill.token_s is not None and kill.recovered_s is None:
                kill.recovered_s = now - kill.at

    def recoveries(self, bus: Bus, present: set[str]) -> None:
        """A kill is recovered once its service's token was seen gone and then back (every token, for the router),
        and the service serves again (:data:`SERVING`)."""
        now = time.monotonic()
        for kill in self.results.kills:
            name = HEALTH.get(kill.service, kill.service)
            if kill.token_s is None:
                if name not in present:
                    kill.gone = True
                elif kill.gone:
                    kill.token_s = now - kill.at
                    if kill.service not in SERVING:
                        kill.recovered_s = kill.token_s
            if kill.token_s is not None and kill.recovered_s is None and kill.service == "memory" \
                    and self.memory_answers(bus):
                kill.recovered_s = time.monotonic() - kill.at
        everyone = {HEALTH.get(s, s) for s in SERVICES if self.child(s) is not None}
        for kill in self.results.router_kills:
            if kill.recovered_s is None:
                if not everyone <= present:
                    kill.gone = True
                elif kill.gone:
                    kill.recovered_s = kill.token_s = now - kill.at

    def memory_answers(self, bus: Bus) -> bool:
        """Whether memory answers a search from its store (not with "store unavailable")."""
        query = SearchQuery(vehicle=bus.vehicle, text="thruster", k=1)
        for raw in bus.ask(bus.keys.memory_search, query, timeout=0.5):
            with contextlib.suppress(PayloadError):
                if decode(raw, SearchResult).error is None:
                    return True
        return False

    # --- the run ----------------------------------------------------------------------------------------

    def run(self) -> BatteryFigures:
        from aura.up import build_commands

        plan = self.plan
        started = time.monotonic()
        host = build_commands(HOST, config=self.config, listen=[self.hub], log_level="INFO")
        with self.supervised(host), open_bus(BusConfig(connect=[self.hub]), "operator") as bus:
            keys = bus.keys
            bus.watch_health(self.inbox)
            for key, tag in ((keys.anomaly, "anomaly"), (keys.dialog_agent("*"), "turn"),
                             (keys.diagnosis_ack_all, "ack"), (keys.diagnosis, "diagnosis"),
                             (keys.telemetry_real, "telemetry"), (keys.telemetry_twin, "twin")):
                bus.subscribe(key, self.inbox, tag=tag)
            self.wait_up(bus, HOST, 120.0)
            from aura.demo import DIVES

            for n in range(plan.dives):
                self.dive(bus, n, DIVES[n % len(DIVES)])
            self.flood(bus)
            self.soak(bus)
            lost = self.settle(bus)
        return {**lost, "seconds": round(time.monotonic() - started, 1)}

    def wait_up(self, bus: Bus, names: Sequence[str], timeout: float) -> None:
        wanted = {HEALTH.get(n, n) for n in names}
        end = time.monotonic() + timeout
        while not wanted <= self.results.alive and time.monotonic() < end:
            self.follow(bus, 0.2, {})
            self.results.alive |= bus.alive(timeout=0.5)
        if not wanted <= self.results.alive:
            raise RuntimeError(f"services never came up: {sorted(wanted - self.results.alive)}")

    def edge_commands(self, config: Path, port: int) -> dict[str, list[str]]:
        from aura.up import build_commands

        return build_commands(EDGE, config=config, connect=[self.hub], log_level="INFO", service_commands={
            "telemetry": ("telemetry", "--mavlink", f"udpin:127.0.0.1:{port}"), "twin": ("twin",),
            "detector": ("detector",)})

    def dive(self, bus: Bus, n: int, spec: Any) -> None:
        from aura.demo import run_once

        fault, seed, profile, fault_at = spec.fault, spec.seed, spec.profile, spec.fault_at
        port = free_port(socket.SOCK_DGRAM)
        state = DiveState(self, n, fault, fault_at)
        sim = [sys.executable, "-m", "aura", "sim", "--mavlink", f"udpout:127.0.0.1:{port}", "--profile", profile,
               "--fault", fault, "--fault-at", str(fault_at), "--seed", str(seed), "--speed", str(self.plan.speed),
               "--duration", str(fault_at + 150)]
        pilots: dict[str, Any] = {}
        started = time.monotonic()
        self.vehicle_t = 0.0
        with self.supervised(self.edge_commands(self.config, port)):
            self.wait_up(bus, SERVICES, 120.0)
            with run_once(sim, self.log):
                end = started + self.plan.dive_timeout_s
                while not state.finished() and time.monotonic() < end:
                    self.follow(bus, 0.1, pilots, state)
                    state.step()
                # what the last kills left to recover
                settle = time.monotonic() + 15.0
                while not self.all_recovered() and time.monotonic() < settle:
                    self.follow(bus, 0.1, pilots, state)
        self.results.dives.append({"fault": fault, "seed": seed, "killed": state.killed,
                                   "stored": state.session_of_fault() in self.results.acked,
                                   "seconds": round(time.monotonic() - started, 1)})

    def all_recovered(self) -> bool:
        return all(k.recovered_s is not None for k in [*self.results.kills, *self.results.router_kills])

    def flood(self, bus: Bus) -> None:
        """Malformed payloads on every key a service reads, while the host services run."""
        keys = bus.keys
        targets = {keys.anomaly: "aura.anomaly/1", keys.characterisation: "aura.characterisation/1",
                   keys.dialog_operator("flood"): "aura.dialog/1", keys.dialog_agent("flood"): "aura.dialog/1",
                   keys.diagnosis: "aura.diagnosis/1", keys.diagnosis_ack("flood"): "aura.diagnosis_ack/1",
                   keys.detector_control: "aura.control/1", keys.telemetry_real: "aura.telemetry/1",
                   keys.telemetry_twin: "aura.telemetry/1"}
        started = time.monotonic()
        sent = 0
        for key, schema in targets.items():
            with bus.session.declare_publisher(key) as publisher:
                for payload in malformed(self.rng, schema, self.plan.malformed_per_key):
                    publisher.put(payload)
                    sent += 1
        for key in (keys.memory_search, keys.knowledge_search, keys.dialog_history("flood")):
            for payload in malformed(self.rng, "aura.search/1", max(1, self.plan.malformed_per_key // 100)):
                with contextlib.suppress(Exception):
                    list(bus.session.get(key, payload=payload, timeout=1.0))
                sent += 1
        self.results.tried["malformed_payloads"] = {"keys": len(targets) + 3, "per_key": self.plan.malformed_per_key,
                                                    "sent": sent, "seconds": round(time.monotonic() - started, 1)}
        self.follow(bus, 1.0, {})

    def soak(self, bus: Bus) -> None:
        """A fault-free mission at 50 Hz; garbage MAVLink and a loaded bus on the way; resident memory sampled."""
        from aura.demo import run_once

        port = free_port(socket.SOCK_DGRAM)
        config = write_config(self.workdir, rate=50.0)
        sim = [sys.executable, "-m", "aura", "sim", "--mavlink", f"udpout:127.0.0.1:{port}", "--profile", "mission",
               "--seed", str(self.rng.randint(1, 10_000)), "--speed", str(self.plan.soak_speed),
               "--duration", str(self.plan.soak_s + 10.0)]
        samples: dict[str, list[tuple[float, float]]] = {}
        pilots: dict[str, Any] = {}
        self.vehicle_t = 0.0
        load = threading.Event()
        unload = threading.Event()
        loaded: list[int] = [0]
        flood: threading.Thread | None = None
        stored_before = len(self.results.acked)
        warm_at: float | None = None  # wall seconds into the soak when its first session was stored
        with self.supervised(self.edge_commands(config, port)):
            self.wait_up(bus, SERVICES, 120.0)
            with run_once(sim, self.log) as proc:
                started = time.monotonic()
                next_sample = 0.0
                garbage = garbage_mavlink(self.rng, self.plan.garbage_frames)
                with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as udp:
                    # on the wall clock: the garbage frames' clock jumps may stop the telemetry's vehicle time
                    expected = self.plan.soak_s / self.plan.soak_speed
                    wall_limit = 6.0 * expected  # a loaded machine flies slower
                    while proc.poll() is None and (elapsed := time.monotonic() - started) < wall_limit:
                        self.follow(bus, 0.1, pilots)
                        if warm_at is None and len(self.results.acked) > stored_before:
                            warm_at = elapsed
                        if elapsed > 0.25 * expected and not load.is_set():
                            load.set()
                            flood = threading.Thread(target=self.saturate, args=(bus, loaded, unload), daemon=True)
                            flood.start()
                        if elapsed > 0.1 * expected:
                            for frame in (next(garbage, None) for _ in range(20)):
                                if frame is not None:
                                    udp.sendto(frame, ("127.0.0.1", port))
                        # after the warm-up (imports, first allocations, the detector's first windows)
                        if time.monotonic() >= next_sample and elapsed > 0.2 * expected:
                            next_sample = time.monotonic() + 2.0
                            for name in SERVICES:
                                child = self.child(name)
                                if child is not None and (mb := rss_mb(child.pid)) is not None:
                                    samples.setdefault(f"{name}:{child.pid}", []).append((elapsed, mb))
                    flown = self.plan.soak_s + 10.0 if proc.poll() == 0 else None  # its --duration, if it got there
                    wall = time.monotonic() - started
                unload.set()
                if flood is not None:
                    flood.join(timeout=30.0)
        # MB per hour of vehicle time: the slope on the wall clock, times wall seconds per vehicle second
        per_vehicle_h = 3600.0 * wall / flown if flown else None
        # After the warm-up: a service's first session loads matplotlib and its fonts (+60 MB, once: measured
        # in-process, flat from the 2nd picture on), so the slope starts once the soak's first session is stored
        # and memory has had time to draw its picture (the painter runs after the acknowledgement).
        warm = max(0.2 * expected, (warm_at or 0.0) + WARM_AFTER_STORED_S)
        samples = {k: [p for p in v if p[0] >= warm] for k, v in samples.items()}
        growth = [_slope(points) * per_vehicle_h for points in samples.values() if len(points) >= 5 and per_vehicle_h]
        self.results.tried["rss_mb"] = {k.split(":")[0]: [round(v[0][1], 1), round(v[-1][1], 1)]
                                        for k, v in samples.items() if v}
        self.results.tried["rss_from_wall_s"] = round(warm, 1)
        self.results.tried["soak"] = {"vehicle_s": flown, "telemetry_hz": 50, "wall_s": round(wall, 1),
                                      "garbage_mavlink_frames": self.plan.garbage_frames,
                                      "bus_load_bytes": loaded[0]}
        self.results.tried["rss_growth_mb_per_h"] = {k.split(":")[0]: round(_slope(v) * per_vehicle_h, 2)
                                                     for k, v in samples.items() if len(v) >= 5 and per_vehicle_h}
        self._rss = max(growth) if growth else None

    def saturate(self, bus: Bus, loaded: list[int], unload: threading.Event) -> None:
        """As much as the bus takes for 20 s (or until the soak ends), on a key of its own, with a subscriber at
        the far end."""
        payload = self.rng.randbytes(256 * 1024)
        started = time.monotonic()
        end = started + 20.0
        with open_bus(BusConfig(connect=[self.hub]), "twin") as far, contextlib.ExitStack() as stack:
            stack.enter_context(far.session.declare_subscriber(f"{far.keys.root}/load/**", lambda _s: None))
            with bus.session.declare_publisher(f"{bus.keys.root}/load/flood") as publisher:
                while time.monotonic() < end and not unload.is_set():
                    publisher.put(payload)
                    loaded[0] += len(payload)
        self.results.tried["bus_load_mb_s"] = round(loaded[0] / max(1e-3, time.monotonic() - started) / 1e6, 1)

    def settle(self, bus: Bus) -> LostFigures:
        """Let the last dialogs finish, then count what was lost."""
        r = self.results
        end = time.monotonic() + 30.0
        while time.monotonic() < end and not (set(r.anomalies) <= r.accounted and r.concluded <= r.acked):
            self.follow(bus, 0.2, {})
        lost_turns = self.lost_operator_turns(bus)
        log = self.log.read_text(errors="replace")
        killed_total = sum(self._killed.values())
        restarts = self._restarts
        recoveries = [k.recovered_s for k in [*r.kills, *r.router_kills] if k.recovered_s is not None]
        unrecovered = sum(1 for k in [*r.kills, *r.router_kills] if k.recovered_s is None)
        return {
            "tried": {"dives": r.dives, "kills": len(r.kills), "router_restarts": len(r.router_kills),
                      "kill_phases": sorted({f"{k.service}@{k.phase}" for k in r.kills}),
                      "recoveries_s": {f"{k.service}@{k.phase}#{i}": _round(k.recovered_s)
                                       for i, k in enumerate([*r.kills, *r.router_kills])},
                      "token_s": {f"{k.service}@{k.phase}#{i}": _round(k.token_s)
                                  for i, k in enumerate([*r.kills, *r.router_kills])},
                      "restarts_from_a_spare": sum(s.promoted for s in self._spares), **r.tried},
            "anomalies": len(r.anomalies), "sessions_concluded": len(r.concluded),
            "operator_turns": sum(len(v) for v in r.sent.values()),
            "lost_anomalies": len(set(r.anomalies) - r.accounted),
            "lost_operator_turns": lost_turns,
            "lost_diagnoses": len(r.concluded - r.acked),
            "crashed_services": max(0, restarts - killed_total),
            "tracebacks": log.count("Traceback (most recent call last)"),
            "rss_growth_mb_per_h": None if self._rss is None else round(self._rss, 2),
            "recovery_s_p50": _round(_percentile(recoveries, 0.5)),
            "recovery_s_p95": _round(_percentile(recoveries, 0.95)),
            "unrecovered": unrecovered,
        }


    def lost_operator_turns(self, bus: Bus) -> int:
        """Operator turns sent that agent_b's history does not hold (asked of agent_b itself)."""
        held: dict[str, int] = {}
        for session in self.results.sent:
            # one reply per turn, all on the same key: none may be consolidated away
            for reply in bus.session.get(bus.keys.dialog_history(session), timeout=5.0,
                                         consolidation=zenoh.ConsolidationMode.NONE):
                if reply.ok is None:
                    continue
                with contextlib.suppress(PayloadError):
                    turn = decode(reply.ok.payload.to_bytes(), DialogTurn)
                    if turn.who == "operator":
                        held[turn.session] = held.get(turn.session, 0) + 1
        return sum(max(0, len(sent) - held.get(session, 0)) for session, sent in self.results.sent.items())


def _round(x: float | None) -> float | None:
    return None if x is None else round(x, 2)


def _slope(points: Sequence[tuple[float, float]]) -> float:
    """Least-squares slope of y on x."""
    n = len(points)
    mx = sum(p[0] for p in points) / n
    my = sum(p[1] for p in points) / n
    sxx = sum((p[0] - mx) ** 2 for p in points)
    return 0.0 if sxx == 0 else sum((p[0] - mx) * (p[1] - my) for p in points) / sxx


class DiveState:
    """One dive's phases: which service dies at each, and when each phase comes."""

    def __init__(self, battery: Battery, n: int, fault: str, fault_at: float) -> None:
        self.battery = battery
        self.n = n
        self.truth = fault.split(":", 1)[0]
        self.fault_at = fault_at
        self.anomaly: Anomaly | None = None
        self.done: set[str] = set()
        self.killed: dict[str, str] = {}
        self.router_phase = PHASES[n % len(PHASES)]
        self.pending: list[str] = []

    def victim(self, phase: str) -> str:
        return SERVICES[(self.n + PHASES.index(phase)) % len(SERVICES)]

    def trigger(self, phase: str) -> None:
        if phase in self.done:
            return
        self.done.add(phase)
        name = self.victim(phase)
        self.battery.kill(name, phase)
        self.killed[phase] = name
        if phase == self.router_phase:
            self.pending.append(ROUTER)

    def step(self) -> None:
        if self.battery.vehicle_t >= self.fault_at - 8.0:
            self.trigger("before_fault")
        if self.pending and self.battery.all_recovered():
            self.battery.kill(self.pending.pop(), self.router_phase)
            self.killed[f"{self.router_phase}+"] = ROUTER

    def on_anomaly(self, anomaly: Anomaly) -> None:
        if self.anomaly is None and anomaly.onset_t >= self.fault_at - EARLY_S:
            self.anomaly = anomaly
            self.trigger("at_anomaly")

    def session_of_fault(self) -> str | None:
        if self.anomaly is None:
            return None
        from aura.services.agent_b.dialog import session_id

        return session_id(self.anomaly.vehicle, self.anomaly.id)

    def on_agent_turn(self) -> None:
        self.trigger("mid_dialog")

    def on_confirmed(self) -> None:
        self.trigger("after_confirmation")

    def on_diagnosis(self) -> None:
        if "after_confirmation" in self.done:
            self.trigger("during_distillation")

    def finished(self) -> bool:
        session = self.session_of_fault()
        return (session is not None and session in self.battery.results.acked and len(self.done) == len(PHASES)
                and not self.pending)


def run(quick: bool, seed: int) -> ReliabilityFigures:
    plan = QUICK if quick else FULL
    workdir = Path(tempfile.mkdtemp(prefix="aura-reliability-"))  # kept: the services' logs are worth a look
    return {**Battery(workdir, plan, seed).run(), "logs": str(workdir / "services.log")}
