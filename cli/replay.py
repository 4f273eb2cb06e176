"""`aura replay FILE.tlog`: a past mission through the pipeline, with the operator in the loop.

The paper's Stage 4, pre-mission knowledge injection: the vehicle-side services replay the log as if
the vehicle were live, the agents characterise and discuss what the detector finds, and what the
operator confirms becomes a case in memory before the next dive. Without ``--connect`` the topside
services (memory, agents) run here as well, meeting at a hub on loopback.
"""

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Annotated, Any

import typer

from aura.common.cli import Session, exit_on, session_options

EDGE = ("telemetry", "twin", "detector")
HOST = ("memory", "agent-a", "agent-b")
# Unattended, the replay ends once the log is over, the pipeline has been quiet QUIET_S and every anomaly has its
# characterisation and Agent B's first turn; or once it has been quiet GIVE_UP_S (wall time) whatever is missing.
QUIET_S = 3.0
GIVE_UP_S = 60.0


@session_options
def replay(  # noqa: PLR0917 (a typer command: one parameter per option)
    log_file: Annotated[Path, typer.Argument(help="A MAVLink telemetry log (.tlog) of a past dive.")],
    replay_speed: Annotated[str, typer.Option("--replay-speed", help="N times real time, or max.")] = "1",
    params: Annotated[str | None, typer.Option(
        "--params", show_default="the config's [twin] params, else bluerov2",
        help="The vehicle's parameter set (bluerov2, heavy_..., or a TOML file).")] = None,
    vehicle: Annotated[str | None, typer.Option(
        "--vehicle", help="A commissioned vehicle profile (`aura commission`): twin and detector load it.")] = None,
    no_dialog: Annotated[bool, typer.Option(
        "--no-dialog", help="Unattended: no dialog; when the log is over, a JSON report of the anomalies, Agent A's "
        "suspected causes and Agent B's leading hypotheses on stdout.")] = False,
    data_dir: Annotated[Path | None, typer.Option(
        "--data-dir", show_default="a new temporary folder", help="Where memory, dialog state, the detector's state "
        "and the services' log go, unless the configuration places them (give your memory's folder to keep the "
        "cases).")] = None,
    *,
    session: Session,
) -> None:
    """Replay a recorded .tlog through telemetry, twin and detector, and talk with the agents about it."""
    from aura.common.bus import free_port, open_bus
    from aura.common.config import BusConfig, ConfigError
    from aura.common.logs import setup_logging
    from aura.demo import run_once, supervised, wait_alive
    from aura.services.telemetry.config import parse_replay_speed
    from aura.settings import check_settings, merged_toml
    from aura.up import build_commands, dialable

    setup_logging(session.log_level)
    if not log_file.is_file():
        raise typer.BadParameter(f"no such log file: {log_file}", param_hint="LOG_FILE")
    from aura.services.telemetry.service import LinkError
    from aura.services.telemetry.survey import survey

    try:
        service_commands = edge_commands(log_file, replay_speed, params=params, vehicle=vehicle,
                                        config=session.config)
    except (OSError, ValueError) as exc:
        raise typer.BadParameter(str(exc), param_hint="--params") from None
    with exit_on("aura replay", ConfigError, ValueError):
        parse_replay_speed(replay_speed)
        user = check_settings(session.config)
        session.bus("aura replay")
    try:  # a log with nothing to replay ends here, with what it held, before any service starts
        found = survey(str(log_file))
    except LinkError as exc:
        raise typer.BadParameter(str(exc), param_hint="LOG_FILE") from None
    if not found.usable:
        typer.echo(f"aura replay: nothing to replay: {found.summary()}", err=True)
        raise typer.Exit(2)
    workdir = data_dir or Path(tempfile.mkdtemp(prefix="aura-replay-"))
    try:
        workdir.mkdir(parents=True, exist_ok=True)
        config = workdir / "aura.toml"
        config.write_text(merged_toml(user, _placed(user, workdir)))
    except OSError as exc:
        typer.echo(f"aura replay: cannot use --data-dir {workdir}: {exc}", err=True)
        raise typer.Exit(2) from None
    connect = list(session.connect)
    if connect and not session.listen:
        # The topside runs elsewhere: only the vehicle side here, joining the given endpoints.
        commands = build_commands(EDGE, config=config, zenoh=session.zenoh, connect=connect,
                                  log_level=session.log_level, service_commands=service_commands)
    else:
        hub = session.listen or [f"tcp/127.0.0.1:{free_port()}"]
        commands = build_commands((*EDGE, *HOST), config=config, zenoh=session.zenoh, connect=connect, listen=hub,
                                  log_level=session.log_level, service_commands=service_commands)
        connect = [dialable(hub[0])]
    # The log is replayed once: telemetry ends with it, while the rest stays up for the dialog. Its few INFO lines
    # say what is being replayed, when the log is over and what it held, which the pilot would otherwise not see
    # (in the dialog, on the terminal; the other services log to their file).
    telemetry = _at_least_info(commands.pop("telemetry"))
    log = workdir / "services.log"  # the terminal is the dialog's, or the report's
    with supervised(commands, log):
        # The log plays only once twin and detector listen, so that its first fault is not missed.
        with open_bus(BusConfig(connect=list(connect)), "operator", say_alone=False) as bus:
            wait_alive(bus, [name for name in commands if name in (*EDGE, *HOST)], timeout=90.0)
            if no_dialog:
                report = Report(bus)
                with run_once(telemetry, log) as process:
                    report.follow(process)
                sys.stdout.write(json.dumps(report.result(log_file, workdir), indent=2) + "\n")
                return
        with run_once(telemetry) as process:
            # The operator's client in the foreground: the pilot answers, confirms, or calls a false alarm.
            operator = [sys.executable, "-m", "aura", "operator", "--config", str(config),
                        *(f for e in connect for f in ("--connect", e))]
            code = subprocess.call(operator)
            if process.poll() is None and not sys.stdin.isatty():
                typer.echo("aura replay: the dialog ended with stdin before the log was over; --no-dialog replays "
                           "unattended", err=True)
                code = code or 1
    typer.echo(f"aura replay: memory, dialog state and logs are in {workdir}", err=True)
    if code:
        raise typer.Exit(code)


def _placed(user: dict[str, Any], workdir: Path) -> dict[str, dict[str, Any]]:
    """What the services write goes under ``workdir``, unless the user's configuration places it."""
    wanted = {"memory": ("data_dir", workdir / "memory"), "agent_b": ("state_dir", workdir / "agent_b"),
              "detector": ("state_file", workdir / "detector-state.msgpack")}
    return {section: {key: str(path)} for section, (key, path) in wanted.items()
            if key not in user.get(section, {})}


class Report:
    """What the pipeline made of the log, read off the bus: each anomaly, its characterisation, its dialog."""

    def __init__(self, bus: Any) -> None:
        from aura.common.bus import Inbox

        self.bus = bus
        self.inbox = Inbox()
        for key, tag in ((bus.keys.anomaly, "anomaly"), (bus.keys.characterisation, "characterisation"),
                         (bus.keys.dialog_agent("*"), "dialog"), (bus.keys.diagnosis, "diagnosis")):
            bus.subscribe(key, self.inbox, tag)
        self.anomalies: dict[str, dict[str, Any]] = {}
        self.sessions: dict[str, str] = {}  # session: anomaly id
        self.diagnoses: dict[str, dict[str, Any]] = {}

    def follow(self, telemetry: "subprocess.Popen[bytes]") -> None:
        """Until the log is over (telemetry exits) and what it raised has been characterised and discussed."""
        last = time.monotonic()
        while True:
            quiet = time.monotonic() - last
            if telemetry.poll() is not None and (quiet > GIVE_UP_S or (quiet > QUIET_S and self.complete())):
                return
            message = self.inbox.get(timeout=0.2)
            if message is not None:
                last = time.monotonic()
                self.take(message.tag, message.payload)

    def complete(self) -> bool:
        return all(e["characterised"] and e["hypotheses"] for e in self.anomalies.values())

    def take(self, tag: str, payload: bytes) -> None:
        from aura.common.schemas import Anomaly, Characterisation, Diagnosis, DialogTurn, PayloadError, decode
        from aura.services.agent_b.dialog import session_id

        try:
            if tag == "anomaly":
                a = decode(payload, Anomaly)
                self.anomalies.setdefault(a.id, {
                    "id": a.id, "onset_t": a.onset_t, "detected_t": a.detected_t, "md2": a.md2,
                    "threshold": a.threshold, "test": a.test, "mode": a.mode, "shares": a.contributions,
                    "characterised": False, "suspected": None, "check": None,
                    "session": session_id(a.vehicle, a.id), "hypotheses": []})
            elif tag == "characterisation":
                c = decode(payload, Characterisation)
                entry = self.anomalies.get(c.anomaly.id)
                if entry is not None:
                    entry["characterised"] = True
                    entry["suspected"] = ({"label": c.suspected.label, "confidence": c.suspected.confidence}
                                          if c.suspected else None)
                    entry["check"] = c.check
                    if c.session:
                        entry["session"] = c.session
            elif tag == "dialog":
                turn = decode(payload, DialogTurn)
                for entry in self.anomalies.values():
                    if entry["session"] == turn.session and turn.hypotheses:
                        entry["hypotheses"] = [{"label": h.label, "probability": h.probability}
                                               for h in turn.hypotheses[:3]]
            elif tag == "diagnosis":
                d = decode(payload, Diagnosis)
                self.diagnoses[d.session] = {"session": d.session, "anomaly": d.anomaly.id,
                                             "label": d.root_cause.label if d.root_cause else None,
                                             "false_alarm": d.false_alarm, "turns": d.turns}
        except PayloadError as exc:
            typer.echo(f"aura replay: ignored a bad payload ({tag}): {exc}", err=True)

    def result(self, log_file: Path, workdir: Path) -> dict[str, Any]:
        return {"log": str(log_file), "data_dir": str(workdir), "anomalies": list(self.anomalies.values()),
                "diagnoses": list(self.diagnoses.values())}


def edge_commands(log_file: Path, replay_speed: str, *, params: str | None, vehicle: str | None,
                  config: Path | None) -> dict[str, tuple[str, ...]]:
    """Each service's command line for the replay. The twin reads the config's `[twin] params` itself unless
    `--params` is given (a flag not given has no default of its own), and the detector takes the frame of the
    parameters the twin flies; a `--vehicle` profile gives both theirs."""
    from aura.common.config import load_section
    from aura.common.profile import for_service
    from aura.common.vehicle import load_params
    from aura.services.twin.config import TwinSettings

    profile = for_service(config, vehicle)
    chosen = params or (profile.twin_params if profile else load_section("twin", TwinSettings, file=config).params)
    frame = load_params(chosen).frame
    with_vehicle = ("--vehicle", vehicle) if vehicle else ()
    return {name: (name,) for name in (*EDGE, *HOST)} | {
        "telemetry": ("telemetry", "--mavlink", str(log_file.resolve()), "--replay-speed", replay_speed),
        "twin": ("twin", *(("--params", params) if params else ()), *with_vehicle),
        "detector": ("detector", *with_vehicle) if profile else ("detector", "--frame", frame),
    }


def _at_least_info(argv: list[str]) -> list[str]:
    """The command with its `--log-level` lowered to INFO if it was set above it."""
    out = list(argv)
    for i, arg in enumerate(out[:-1]):
        if arg == "--log-level" and out[i + 1].upper() not in ("DEBUG", "INFO"):
            out[i + 1] = "INFO"
    return out
