"""`aura demo`: the whole loop on one machine, twice.

Every service runs as its own process and Zenoh peer on loopback, meeting at a hub, as `aura up` runs
them; a simulated BlueROV2 speaks MAVLink over UDP to the telemetry service. The demo itself is the
pilot's terminal: a scripted operator who knows the injected fault (or a person, with
``--interactive``). The first dive meets a fault with an empty memory; the second dive meets a similar
fault (another magnitude, the other side) and shows what was learned.
"""

import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Annotated

import typer

from aura.common import plots
from aura.common.bus import Bus, Inbox, free_port, open_bus
from aura.common.config import BusConfig
from aura.common.schemas import (
    Anomaly,
    Characterisation,
    Diagnosis,
    DiagnosisAck,
    DialogTurn,
    PayloadError,
    decode,
)
from aura.common.service import interrupt_on_signals, stop_process_group
from aura.common.taxonomy import Taxonomy, load_taxonomy
from aura.lab.evaluation import ScriptedOperator

EDGE = ("telemetry", "twin", "detector")
HOST = ("memory", "agent-a", "agent-b")
HEALTH_NAMES = {"agent-a": "agent_a", "agent-b": "agent_b"}


@dataclass(frozen=True)
class Dive:
    """One simulated dive: a pilot profile and the fault the simulator injects (the operator's truth)."""

    title: str
    fault: str
    profile: str = "transit"
    fault_at: float = 25.0
    seed: int = 1

    @property
    def truth(self) -> str:
        return self.fault.split(":", 1)[0]


# Flights on which the first snag is one the taxonomy's patterns cannot settle alone (line caught on the frame
# looks much the same: the pilot's answers find it in two turns) and the second, milder and from the other
# quarter, is recognised from the first's case (one turn). A snag pulling sideways no longer serves: the battery
# current tells it from a dead thruster at once. The simulator keeps its messages on the vehicle clock, so a dive
# gives the same anomaly at any --speed and load.
DIVES = (
    Dive("first dive: the tether snags astern and pulls back, a little to starboard",
         "tether_snag:force=40,azimuth=170", seed=34),
    Dive("second dive: a milder snag astern, pulling back a little to port", "tether_snag:force=30,azimuth=190",
         seed=44),
)


@dataclass
class DiveResult:
    dive: Dive
    anomaly: Anomaly | None = None
    characterisation: Characterisation | None = None
    transcript: list[DialogTurn] = field(default_factory=list)
    diagnosis: Diagnosis | None = None
    ack: DiagnosisAck | None = None
    seconds: float = 0.0

    @property
    def turns(self) -> int:
        return sum(1 for turn in self.transcript if turn.who == "operator")


def write_config(workdir: Path, llm: str) -> Path:
    """One TOML file for every service of the demo: their state lives in the demo's folder."""
    path = workdir / "aura.toml"
    path.write_text(
        "\n".join([
            "[memory]", f'data_dir = "{workdir / "memory"}"', "",
            "[agent_b]", f'state_dir = "{workdir / "agent_b"}"', f'llm = "{llm}"', "",
            "[agent_a.llm]", f'backend = "{llm}"', "",
            "[detector]", f'state_file = "{workdir / "detector-state.msgpack"}"', "",
        ])
        + "\n"
    )
    return path


@contextmanager
def supervised(commands: dict[str, list[str]], log_file: Path | None = None) -> Iterator[None]:
    """The commands under `aura up`'s supervisor, in a thread, stopped on leaving.

    With ``log_file``, the services write their logs there instead of the terminal.
    """
    from aura.up import Supervisor

    stop = threading.Event()
    if log_file is None:
        supervisor = Supervisor(commands, stop_timeout=5.0, kill_timeout=2.0)
    else:
        def to_log(argv: Sequence[str]) -> "subprocess.Popen[bytes]":
            with log_file.open("ab") as out:
                return subprocess.Popen(list(argv), process_group=0, stdout=out, stderr=subprocess.STDOUT)

        supervisor = Supervisor(commands, stop_timeout=5.0, kill_timeout=2.0, spawn=to_log)
    thread = threading.Thread(target=supervisor.run, args=(stop,), name="supervisor", daemon=True)
    thread.start()
    try:
        with interrupt_on_signals():  # SIGTERM or a closed terminal: stop the services, not only ourselves
            yield
    finally:
        stop.set()
        thread.join(timeout=15.0)


def wait_alive(bus: Bus, names: Sequence[str], timeout: float) -> None:
    wanted = {HEALTH_NAMES.get(name, name) for name in names}
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        missing = wanted - bus.alive(timeout=0.5)
        if not missing:
            return
        time.sleep(0.2)
    raise RuntimeError(f"services did not come up within {timeout:.0f} s: {', '.join(sorted(missing))}")


Answer = Callable[[DialogTurn], DialogTurn | None]


class Console:
    """What the pilot sees: the payloads as they arrive, in a few lines each."""

    def __init__(self, file: IO[str] | None = None) -> None:
        from rich.console import Console as RichConsole

        self.rich = RichConsole(highlight=False, file=file)

    def rule(self, text: str) -> None:
        self.rich.rule(text)

    def anomaly(self, anomaly: Anomaly) -> None:
        top = sorted(anomaly.contributions.items(), key=lambda item: item[1], reverse=True)[:3]
        shares = ", ".join(f"{name} {share:.0%}" for name, share in top)
        self.rich.print(f"[bold red]anomaly[/] {anomaly.id} at t={anomaly.detected_t:.1f} s "
                        f"(onset {anomaly.onset_t:.1f} s): MD² {anomaly.md2:.0f} > {anomaly.threshold:.0f}; {shares}")
        for entry in anomaly.signature[:4]:
            self.rich.print(f"   {entry.mavlink_msg}.{entry.field}: expected {entry.expected:.1f}, "
                            f"observed {entry.observed:.1f} {entry.unit}")

    def characterisation(self, characterisation: Characterisation) -> None:
        suspected = characterisation.suspected
        cause = f"{suspected.label} ({suspected.confidence:.0%})" if suspected else "none named"
        self.rich.print(f"[bold cyan]Agent A[/] [{characterisation.backend}] {characterisation.text}")
        self.rich.print(f"   suspected cause: {cause}; check: {characterisation.check or '-'}; "
                        f"past cases: {', '.join(c.case_id for c in characterisation.retrieved) or 'none'}")

    def turn(self, turn: DialogTurn) -> None:
        if turn.who == "agent":
            self.rich.print(f"[bold green]Agent B[/] (turn {turn.turn}, {turn.kind}) {turn.text}")
            for hypothesis in turn.hypotheses[:3]:
                self.rich.print(f"   {hypothesis.probability:.0%} {hypothesis.label}")
        else:
            self.rich.print(f"[bold yellow]operator[/] ({turn.kind}) {turn.text}")

    def learned(self, diagnosis: Diagnosis, ack: DiagnosisAck) -> None:
        label = diagnosis.root_cause.label if diagnosis.root_cause else "?"
        self.rich.print(f"[bold magenta]memory[/] stored case {ack.case_id} ({label}); lesson: "
                        f"{diagnosis.corrected_characterisation}")


def interactive_answer(console: Console, session: str) -> Answer:
    """Ask the person at the terminal; the operator client's own parser reads the reply."""
    from aura.services.operator.commands import parse_command

    def answer(agent_turn: DialogTurn) -> DialogTurn | None:
        while True:
            line = console.rich.input("[bold yellow]you>[/] ")
            try:
                return parse_command(line, session=session, turn=agent_turn.turn + 1, check=agent_turn.check)
            except ValueError as exc:
                console.rich.print(f"[red]{exc}[/]")

    return answer


@contextmanager
def run_once(argv: Sequence[str], log_file: Path | None = None) -> Iterator[subprocess.Popen[bytes]]:
    """A command that is not restarted when it ends (a dive, a log replay), stopped on leaving."""
    out = log_file.open("ab") if log_file else None
    process = subprocess.Popen(list(argv), process_group=0, stdout=out, stderr=subprocess.STDOUT if out else None)
    try:
        yield process
    finally:
        stop_process_group(process, signal.SIGINT, timeout=5.0)
        if out:
            out.close()


def run_dive(bus: Bus, inbox: Inbox, dive: Dive, console: Console, *, mavlink_port: int, hub: str,
             config: Path, speed: float, interactive: bool, timeout: float,
             log_file: Path | None = None) -> DiveResult:
    """Start the vehicle side and the simulator for one dive; follow the payloads to a stored lesson."""
    from aura.up import build_commands

    started = time.monotonic()
    result = DiveResult(dive)
    commands = build_commands(EDGE, config=config, connect=[hub], log_level="INFO", service_commands={
        "telemetry": ("telemetry", "--mavlink", f"udpin:127.0.0.1:{mavlink_port}"),
        "twin": ("twin",), "detector": ("detector",),
    })
    sim = [sys.executable, "-m", "aura", "sim", "--mavlink", f"udpout:127.0.0.1:{mavlink_port}",
           "--profile", dive.profile, "--fault", dive.fault, "--fault-at", str(dive.fault_at),
           "--seed", str(dive.seed), "--speed", str(speed), "--duration", str(dive.fault_at + 120)]
    follower = Follower(result, console, bus, interactive)
    with supervised(commands, log_file):
        wait_alive(bus, EDGE, timeout=60.0)
        with run_once(sim, log_file):
            deadline = time.monotonic() + timeout
            while (result.ack is None or result.diagnosis is None) and time.monotonic() < deadline:
                message = inbox.get(timeout=0.5)
                if message is None:
                    continue
                try:
                    follower.handle(message.tag, message.payload)
                except PayloadError as exc:
                    console.rich.print(f"[red]ignored a bad payload on {message.key}: {exc}[/]")
    result.seconds = time.monotonic() - started
    return result


# An anomaly whose onset comes this long before the injected fault's is one the scripted pilot, who sees nothing
# wrong with the vehicle yet, calls a false alarm (the detector's onset may lead the fault's by a sample or two).
EARLY_S = 1.0


@dataclass
class Follower:
    """Reads one dive's payloads as they arrive and answers the agent as the pilot."""

    result: DiveResult
    console: Console
    bus: Bus
    interactive: bool
    taxonomy: Taxonomy = field(default_factory=load_taxonomy)
    answerers: dict[str, Answer] = field(default_factory=dict)
    # the sessions of anomalies raised before the fault began, which the scripted pilot calls false alarms
    early: set[str] = field(default_factory=set)

    def handle(self, tag: str, payload: bytes) -> None:
        result, console = self.result, self.console
        if tag == "anomaly" and result.anomaly is None:
            anomaly = decode(payload, Anomaly)
            console.anomaly(anomaly)
            if not self.interactive and anomaly.onset_t < result.dive.fault_at - EARLY_S:
                self.early.add(_session_of(anomaly))
                console.rich.print(f"   raised before the fault began (t={result.dive.fault_at:.0f} s): the pilot "
                                   "sees nothing wrong with the vehicle")
            else:
                result.anomaly = anomaly
        elif tag == "characterisation" and result.characterisation is None:
            characterisation = decode(payload, Characterisation)
            if _session_of(characterisation.anomaly) not in self.early:
                result.characterisation = characterisation
                console.characterisation(characterisation)
        elif tag == "dialog":
            self.dialog(decode(payload, DialogTurn))
        elif tag == "diagnosis":
            diagnosis = decode(payload, Diagnosis)
            if self._ours(diagnosis.session) and result.diagnosis is None:
                result.diagnosis = diagnosis
                self._learned()
        elif tag == "ack":
            ack = decode(payload, DiagnosisAck)
            if ack.stored and result.ack is None and self._ours(ack.session):
                result.ack = ack
                self._learned()

    def _ours(self, session: str) -> bool:
        """A session of this dive's fault: agent_b may still be resending an earlier dive's diagnosis, and a false
        alarm's is archived but teaches nothing."""
        return session in self.answerers and session not in self.early

    def _learned(self) -> None:
        """Say what was stored once both the diagnosis and memory's ack are in: they come from two services, and
        memory's ack may overtake agent_b's diagnosis on the way here."""
        if self.result.diagnosis is not None and self.result.ack is not None:
            self.console.learned(self.result.diagnosis, self.result.ack)

    def dialog(self, turn: DialogTurn) -> None:
        if turn.who != "agent":
            return
        if turn.session not in self.answerers:
            if turn.session in self.early:
                self.answerers[turn.session] = false_alarm_answer
            elif self.interactive:
                self.answerers[turn.session] = interactive_answer(self.console, turn.session)
            else:
                self.answerers[turn.session] = ScriptedOperator(self.result.dive.truth, self.taxonomy,
                                                                vehicle=turn.vehicle).respond
        counted = turn.session not in self.early  # the dive's turns are its fault's dialog
        if counted:
            self.result.transcript.append(turn)
        self.console.turn(turn)
        reply = self.answerers[turn.session](turn)
        if reply is not None:
            if counted:
                self.result.transcript.append(reply)
            self.console.turn(reply)
            self.bus.put(self.bus.keys.dialog_operator(turn.session), reply)


def _session_of(anomaly: Anomaly) -> str:
    """The dialog session agent_b opens for an anomaly."""
    from aura.services.agent_b.dialog import session_id

    return session_id(anomaly.vehicle, anomaly.id)


def false_alarm_answer(turn: DialogTurn) -> DialogTurn | None:
    """The scripted pilot's word on an anomaly raised before the fault began: nothing is wrong, a false alarm."""
    if turn.kind == "conclusion":
        return None
    return DialogTurn(vehicle=turn.vehicle, t=turn.t, seq=turn.turn + 1, session=turn.session, turn=turn.turn + 1,
                      who="operator", kind="false_alarm", text="Nothing is wrong with the vehicle: a false alarm.")


def run_demo(workdir: Path, *, dives: Sequence[Dive] = DIVES, interactive: bool = False, speed: float = 4.0,
             llm: str = "rules", timeout: float = 90.0, console: Console | None = None) -> list[DiveResult]:
    """Both dives, end to end, with every service as a real process; returns what each dive showed."""
    from aura.up import build_commands

    console = console or Console()
    if not plots.available():
        console.rich.print(plots.MISSING)
    config = write_config(workdir, llm)
    log_file = workdir / "services.log"
    hub = f"tcp/127.0.0.1:{free_port()}"
    results: list[DiveResult] = []
    with supervised(build_commands(HOST, config=config, listen=[hub], log_level="INFO"), log_file):
        bus_config = BusConfig(connect=[hub])
        with open_bus(bus_config, "operator") as bus:
            inbox = Inbox()
            keys = bus.keys
            bus.subscribe(keys.anomaly, inbox, "anomaly")
            bus.subscribe(keys.characterisation, inbox, "characterisation")
            bus.subscribe(keys.dialog_all, inbox, "dialog")
            bus.subscribe(keys.diagnosis, inbox, "diagnosis")
            bus.subscribe(keys.diagnosis_ack_all, inbox, "ack")
            console.rule("starting memory, Agent A and Agent B")
            wait_alive(bus, HOST, timeout=90.0)
            for dive in dives:
                console.rule(dive.title)
                results.append(run_dive(bus, inbox, dive, console, mavlink_port=free_port(socket.SOCK_DGRAM),
                                        hub=hub, config=config, speed=speed, interactive=interactive,
                                        timeout=timeout, log_file=log_file))
    summary(console, results)
    console.rich.print(f"The services' logs, memory, session archives and pictures are in {workdir}")
    return results


def summary(console: Console, results: Sequence[DiveResult]) -> None:
    console.rule("what AURA learned")
    for result in results:
        label = result.diagnosis.root_cause.label if result.diagnosis and result.diagnosis.root_cause else "-"
        suspected = result.characterisation.suspected if result.characterisation else None
        console.rich.print(
            f"{result.dive.title}: diagnosis {label} in {result.turns} operator turn(s); Agent A suspected "
            f"{suspected.label if suspected else 'nothing'}; {result.seconds:.0f} s"
        )


def demo(
    interactive: Annotated[bool, typer.Option("--interactive", help="Answer the agent yourself.")] = False,
    speed: Annotated[float, typer.Option("--speed", help="Simulated time per wall-clock second.")] = 4.0,
    llm: Annotated[str, typer.Option("--llm", help="rules (no model needed) or ollama.")] = "rules",
    data_dir: Annotated[
        Path | None, typer.Option("--data-dir", help="Keep the demo's memory and state here (default: a new temp dir).")
    ] = None,
) -> None:
    """A simulated vehicle with a fault, every service, a scripted operator, and what was learned."""
    from aura.common.logs import setup_logging

    setup_logging("WARNING")
    # Kept afterwards: the archive, its pictures and the logs are worth a look.
    workdir = data_dir or Path(tempfile.mkdtemp(prefix="aura-demo-"))
    workdir.mkdir(parents=True, exist_ok=True)
    results = run_demo(workdir, interactive=interactive, speed=speed, llm=llm)
    if not all(result.ack for result in results):
        raise typer.Exit(1)
