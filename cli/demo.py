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
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, TYPE_CHECKING, Annotated, Any

import typer

from aura.common import plots
from aura.common.bus import Bus, Inbox, free_port, open_bus
from aura.common.cli import Session, exit_on, session_options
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

if TYPE_CHECKING:
    from aura.answers import Lines

EDGE = ("telemetry", "twin", "detector")
HOST = ("memory", "agent-a", "agent-b")
HEALTH_NAMES = {"agent-a": "agent_a", "agent-b": "agent_b", "gcs-bridge": "gcs_bridge"}
# Where QGroundControl and Cockpit listen on the pilot's own machine: the demo's words reach them too.
GCS = "udpout:127.0.0.1:14550"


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
        """The pilot's replies the diagnosis was reached on, as agent_b counts them: a reply to a question that
        new evidence re-asked, sent while the conclusion was on its way, is not one of them."""
        if self.diagnosis is not None:
            return self.diagnosis.turns
        return sum(1 for turn in self.transcript if turn.who == "operator")


def write_config(workdir: Path, llm: str, user: Mapping[str, Any] | None = None) -> Path:
    """One TOML file for every service of the demo, the user's settings under the demo's: their state lives in the
    demo's folder."""
    from aura.settings import merged_toml

    path = workdir / "aura.toml"
    path.write_text(merged_toml(user or {}, {
        "memory": {"data_dir": str(workdir / "memory")},
        "agent_b": {"state_dir": str(workdir / "agent_b"), "llm": llm},
        "agent_a": {"llm.backend": llm},
        "detector": {"state_file": str(workdir / "detector-state.msgpack")},
    }))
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


def escape(text: str) -> str:
    """Payload text as rich prints it, its brackets not taken for markup (rich imported when the demo runs)."""
    from rich.markup import escape as rich_escape

    return rich_escape(text)


class Console:
    """What the pilot sees: the payloads as they arrive, in a few lines each.

    Through a pipe nothing is wrapped (a line is one item, whatever the reader's width); on a terminal rich wraps at
    the terminal's width.
    """

    def __init__(self, file: IO[str] | None = None) -> None:
        from rich.console import Console as RichConsole

        self.rich = RichConsole(highlight=False, file=file)
        self.rich.soft_wrap = not self.rich.is_terminal
        self.taxonomy = load_taxonomy()
        self._opening: dict[str, str] = {}  # session: Agent A's words, said once
        self._counts: dict[str, dict[str, int]] = {}

    def rule(self, text: str) -> None:
        self.rich.rule(text)

    def anomaly(self, anomaly: Anomaly) -> None:
        from aura.common import words

        self.rich.print(f"[bold red]anomaly[/] {anomaly.id} at t={anomaly.detected_t:.1f} s "
                        f"(onset {anomaly.onset_t:.1f} s): the vehicle moves unlike its twin "
                        f"(MD² {anomaly.md2:.0f}, alarm above {anomaly.threshold:.0f})")
        if anomaly.contributions:
            self.rich.print(f"   where it departs (share of MD²): {words.shares(anomaly.contributions)}")
        for entry in anomaly.signature[:4]:
            depth = entry.channel == "depth"
            self.rich.print(f"   {words.channel_words(entry.channel)} ({entry.mavlink_msg}.{entry.field}): twin "
                            f"{words.quantity(entry.expected, entry.unit, depth=depth)}, vehicle "
                            f"{words.quantity(entry.observed, entry.unit, depth=depth)}")

    def characterisation(self, characterisation: Characterisation) -> None:
        suspected = characterisation.suspected
        cause = f"{suspected.label} ({suspected.confidence:.0%})" if suspected else "none named"
        self.rich.print(f"[bold cyan]Agent A[/] ({escape(characterisation.backend)}) {escape(characterisation.text)}")
        self.rich.print(f"   suspected cause: {cause}; check: {characterisation.check or '-'}; "
                        f"past cases: {', '.join(c.case_id for c in characterisation.retrieved) or 'none'}")
        self._opening[_session_of(characterisation.anomaly)] = characterisation.text

    def turn(self, turn: DialogTurn) -> None:
        # numbered as the summary counts: the agent's questions and the pilot's replies, each from 1
        counts = self._counts.setdefault(turn.session, {"agent": 0, "operator": 0})
        counts[turn.who] += 1
        if turn.who == "agent":
            label = "conclusion" if turn.kind == "conclusion" else f"question {counts['agent']}"
        else:
            label = f"reply {counts['operator']}: {turn.kind.replace('_', ' ')}"
        if turn.who == "agent":
            text = turn.text
            said = self._opening.get(turn.session)
            if said and said in text:  # agent_b opens with Agent A's paragraph, printed just above
                start = text.find(said)
                head = text[:start].rstrip()
                head = head[:head.rfind("Agent A")].rstrip(" :") if "Agent A" in head else head
                text = f"{head}: as Agent A says above.{text[start + len(said):]}".lstrip(": ")
            self.rich.print(f"[bold green]Agent B[/] ({label}) {escape(text)}")
            for hypothesis in turn.hypotheses[:3]:
                self.rich.print(f"   {hypothesis.probability:.0%} {hypothesis.label}")
        else:
            self.rich.print(f"[bold yellow]operator[/] ({label}) {escape(turn.text)}")

    def prompt(self) -> None:
        self.rich.print("[bold yellow]you>[/] ", end="")

    def learned(self, diagnosis: Diagnosis, ack: DiagnosisAck) -> None:
        from aura.common import words

        label = diagnosis.root_cause.label if diagnosis.root_cause else "?"
        self.rich.print(f"[bold magenta]memory[/] stored case {ack.case_id} ({label}); lesson: "
                        f"{escape(words.lesson(diagnosis, self.taxonomy))}")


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
             log_file: Path | None = None, lines: "Lines | None" = None, log_level: str = "INFO") -> DiveResult:
    """Start the vehicle side and the simulator for one dive; follow the payloads to a stored lesson."""
    from aura.up import build_commands

    started = time.monotonic()
    result = DiveResult(dive)
    commands = build_commands(EDGE, config=config, connect=[hub], log_level=log_level, service_commands={
        "telemetry": ("telemetry", "--mavlink", f"udpin:127.0.0.1:{mavlink_port}"),
        "twin": ("twin",), "detector": ("detector",),
    })
    sim = [sys.executable, "-m", "aura", "sim", "--config", str(config), "--log-level", log_level,
           "--mavlink", f"udpout:127.0.0.1:{mavlink_port}",
           "--profile", dive.profile, "--fault", dive.fault, "--fault-at", str(dive.fault_at),
           "--seed", str(dive.seed), "--speed", str(speed), "--duration", str(dive.fault_at + 120)]
    follower = Follower(result, console, bus, interactive, lines=lines)
    with supervised(commands, log_file):
        wait_alive(bus, EDGE, timeout=60.0)
        with run_once(sim, log_file):
            deadline = time.monotonic() + timeout
            while (result.ack is None or result.diagnosis is None) and (
                    time.monotonic() < deadline or follower.pending is not None):  # the pilot may take time
                follower.poll()
                message = inbox.get(timeout=0.1 if lines else 0.5)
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
    lines: "Lines | None" = None  # the pilot's replies, in --interactive
    pending: DialogTurn | None = None  # the agent's turn that waits for the pilot's reply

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
            else:
                # the person at the terminal answers when there is one; this pilot when the script runs out
                self.answerers[turn.session] = ScriptedOperator(self.result.dive.truth, self.taxonomy,
                                                                vehicle=turn.vehicle).respond
        counted = turn.session not in self.early  # the dive's turns are its fault's dialog
        if counted:
            self.result.transcript.append(turn)
        self.console.turn(turn)
        if turn.kind == "conclusion":
            return  # a conclusion asks for nothing
        if self.lines is not None and counted and not self.lines.ended:
            self.pending = turn
            self.console.prompt()
            return
        self._reply(turn, self.answerers[turn.session](turn))

    def _reply(self, turn: DialogTurn, reply: DialogTurn | None) -> None:
        if reply is None:
            return
        if turn.session not in self.early:
            self.result.transcript.append(reply)
        self.console.turn(reply)
        self.bus.put(self.bus.keys.dialog_operator(turn.session), reply)

    def poll(self) -> None:
        """The pilot's line for the question waiting, if one came; the loop calls this between payloads."""
        from aura.common.commands import parse_command

        turn, lines = self.pending, self.lines
        if turn is None or lines is None:
            return
        line = lines.take()
        if line is None:
            if lines.ended:
                self.pending = None
                self.console.rich.print("\n[dim]no more answers on stdin: the scripted pilot answers from here on[/]")
                self._reply(turn, self.answerers[turn.session](turn))
            return
        if not lines.tty:
            self.console.rich.print(line, markup=False, highlight=False)  # a piped line is not echoed
        try:
            reply = parse_command(line, session=turn.session, turn=turn.turn + 1, check=turn.check,
                                  taxonomy=self.taxonomy, vehicle=turn.vehicle, t=turn.t)
        except ValueError as exc:
            self.console.rich.print(f"[red]{exc}[/]")
            reply = None
        if reply is None:
            self.console.prompt()
            return
        self.pending = None
        self._reply(turn, reply)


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
             llm: str = "rules", timeout: float = 90.0, console: Console | None = None,
             gcs: Sequence[str] = (GCS,), user: Mapping[str, Any] | None = None,
             session: Session | None = None) -> list[DiveResult]:
    """Both dives, end to end, with every service as a real process; returns what each dive showed.

    ``gcs``: the ground stations the bridge tells, as MAVLink STATUSTEXT (none: no bridge).
    """
    from aura.up import SERVICE_COMMANDS, build_commands, dialable

    console = console or Console()
    session = session or Session()
    if not plots.available():
        console.rich.print(plots.MISSING)
    config = write_config(workdir, llm, user)
    log_file = workdir / "services.log"
    hub = session.listen[0] if session.listen else f"tcp/127.0.0.1:{free_port()}"
    results: list[DiveResult] = []
    host = (*HOST, "gcs-bridge") if gcs else HOST
    from aura.answers import Lines

    lines = Lines() if interactive else None
    bridge = (*SERVICE_COMMANDS["gcs-bridge"], *(f for endpoint in gcs for f in ("--mavlink", endpoint)))
    commands = build_commands(host, config=config, zenoh=session.zenoh, connect=session.connect,
                              listen=session.listen or [hub], log_level=session.log_level,
                              service_commands={**SERVICE_COMMANDS, "gcs-bridge": bridge})
    with supervised(commands, log_file):
        bus_config = BusConfig(connect=[dialable(hub)])
        with open_bus(bus_config, "operator", say_alone=False) as bus:
            inbox = Inbox()
            keys = bus.keys
            bus.subscribe(keys.anomaly, inbox, "anomaly")
            bus.subscribe(keys.characterisation, inbox, "characterisation")
            bus.subscribe(keys.dialog_all, inbox, "dialog")
            bus.subscribe(keys.diagnosis, inbox, "diagnosis")
            bus.subscribe(keys.diagnosis_ack_all, inbox, "ack")
            console.rule("starting memory, Agent A and Agent B")
            wait_alive(bus, host, timeout=90.0)
            if gcs:
                console.rich.print(f"Anomalies and diagnoses go to your ground station too, as MAVLink STATUSTEXT "
                                   f"from component 192: {', '.join(gcs)}")
            for dive in dives:
                console.rule(dive.title)
                results.append(run_dive(bus, inbox, dive, console, mavlink_port=free_port(socket.SOCK_DGRAM),
                                        hub=dialable(hub), log_level=session.log_level, config=config, speed=speed,
                                        interactive=interactive,
                                        timeout=timeout, log_file=log_file, lines=lines))
    summary(console, results)
    console.rich.print(f"The services' logs, memory, session archives and pictures are in {workdir}")
    return results


def summary(console: Console, results: Sequence[DiveResult]) -> None:
    from aura.common import words

    console.rule("what AURA learned")
    for result in results:
        label = result.diagnosis.root_cause.label if result.diagnosis and result.diagnosis.root_cause else "-"
        suspected = result.characterisation.suspected if result.characterisation else None
        console.rich.print(
            f"{result.dive.title}: {label} confirmed after {words.replies(result.turns)}; Agent A suspected "
            f"{suspected.label if suspected else 'nothing'}; {result.seconds:.0f} s"
        )


LLMS = ("rules", "ollama")


@session_options
def demo(
    interactive: Annotated[bool, typer.Option("--interactive", help="Answer the agent yourself (or pipe the "
                                              "answers in, one a line).")] = False,
    speed: Annotated[float, typer.Option("--speed", min=0.1, max=100.0,
                                         help="Simulated time per wall-clock second.")] = 4.0,
    llm: Annotated[str, typer.Option("--llm", help="The agents' backend: rules (no model needed) or ollama.")
                   ] = "rules",
    gcs: Annotated[list[str] | None, typer.Option(
        "--gcs", show_default=GCS, help="A ground station to tell, as MAVLink STATUSTEXT (repeatable; off: none).")
    ] = None,
    data_dir: Annotated[Path | None, typer.Option(
        "--data-dir", show_default="a new temporary folder", help="Where the demo keeps memory, state and logs.")
    ] = None,
    *,
    session: Session,
) -> None:
    """A simulated vehicle with a fault, every service, a scripted operator, and what was learned.

    --config's settings apply to every service, under the demo's own folders; --listen is where the demo's
    services meet (so `aura operator --connect` can join); --log-level is the services' log, in DATA_DIR/services.log.
    """
    from aura.common.config import ConfigError
    from aura.common.logs import setup_logging
    from aura.settings import check_settings

    setup_logging("WARNING")  # the terminal is the pilot's: the services log to their file
    with exit_on("aura demo", ConfigError):
        if llm not in LLMS:
            raise ConfigError(f"--llm must be {' or '.join(LLMS)}, not {llm!r}")
        user = check_settings(session.config)
        session.bus("aura demo")
    endpoints = [] if gcs and [g.lower() for g in gcs] == ["off"] else list(gcs or [GCS])
    # Kept afterwards: the archive, its pictures and the logs are worth a look.
    workdir = data_dir or Path(tempfile.mkdtemp(prefix="aura-demo-"))
    try:
        workdir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        typer.echo(f"aura demo: cannot use --data-dir {workdir}: {exc}", err=True)
        raise typer.Exit(2) from None
    results = run_demo(workdir, interactive=interactive, speed=speed, llm=llm, gcs=endpoints, user=user,
                       session=session)
    if not all(result.ack for result in results):
        raise typer.Exit(1)
