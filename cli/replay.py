"""`aura replay FILE.tlog`: a past mission through the pipeline, with the operator in the loop.

The paper's Stage 4, pre-mission knowledge injection: the vehicle-side services replay the log as if
the vehicle were live, the agents characterise and discuss what the detector finds, and what the
operator confirms becomes a case in memory before the next dive. Without ``--connect`` the topside
services (memory, agents) run here as well, meeting at a hub on loopback.
"""

import subprocess
import sys
from pathlib import Path
from typing import Annotated

import typer

from aura.common.cli import ConfigOption, ConnectOption, LogLevelOption

EDGE = ("telemetry", "twin", "detector")
HOST = ("memory", "agent-a", "agent-b")


def replay(  # noqa: PLR0917 (a typer command: one parameter per option)
    log_file: Annotated[Path, typer.Argument(help="A MAVLink telemetry log (.tlog) of a past dive.")],
    replay_speed: Annotated[str, typer.Option("--replay-speed", help="N times real time, or max.")] = "1",
    params: Annotated[
        str, typer.Option("--params", help="The vehicle's parameter set (bluerov2, heavy_..., or a TOML file).")
    ] = "bluerov2",
    config: ConfigOption = None,
    connect: ConnectOption = None,
    log_level: LogLevelOption = "WARNING",
) -> None:
    """Replay a recorded .tlog through telemetry, twin and detector, and talk with the agents about it."""
    from aura.common.bus import free_port, open_bus
    from aura.common.config import BusConfig
    from aura.common.logs import setup_logging
    from aura.common.vehicle import load_params
    from aura.demo import run_once, supervised, wait_alive
    from aura.up import build_commands

    setup_logging(log_level)
    if not log_file.is_file():
        raise typer.BadParameter(f"no such log file: {log_file}", param_hint="LOG_FILE")
    from aura.services.telemetry.service import LinkError
    from aura.services.telemetry.survey import survey

    try:
        frame = load_params(params).frame
    except (OSError, ValueError) as exc:
        raise typer.BadParameter(str(exc), param_hint="--params") from None
    try:  # a log with nothing to replay ends here, with what it held, before any service starts
        found = survey(str(log_file))
    except LinkError as exc:
        raise typer.BadParameter(str(exc), param_hint="LOG_FILE") from None
    if not found.usable:
        typer.echo(f"aura replay: nothing to replay: {found.summary()}", err=True)
        raise typer.Exit(2)
    service_commands: dict[str, tuple[str, ...]] = {name: (name,) for name in (*EDGE, *HOST)} | {
        "telemetry": ("telemetry", "--mavlink", str(log_file.resolve()), "--replay-speed", replay_speed),
        "twin": ("twin", "--params", params),
        "detector": ("detector", "--frame", frame),
    }
    if connect:
        # The topside runs elsewhere: only the vehicle side here, joining the given endpoints.
        commands = build_commands(EDGE, config=config, connect=connect, log_level=log_level,
                                  service_commands=service_commands)
    else:
        hub = f"tcp/127.0.0.1:{free_port()}"
        commands = build_commands((*EDGE, *HOST), config=config, listen=[hub], log_level=log_level,
                                  service_commands=service_commands)
        connect = [hub]
    # The log is replayed once: telemetry ends with it, while the rest stays up for the dialog. Its few INFO lines
    # say what is being replayed, when the log is over and what it held, which the pilot would otherwise not see.
    telemetry = _at_least_info(commands.pop("telemetry"))
    operator = [sys.executable, "-m", "aura", "operator", *(f for e in connect for f in ("--connect", e))]
    if config:
        operator += ["--config", str(config)]
    with supervised(commands):
        # The log plays only once twin and detector listen, so that its first fault is not missed.
        with open_bus(BusConfig(connect=list(connect)), "operator") as bus:
            wait_alive(bus, [name for name in commands if name in (*EDGE, *HOST)], timeout=90.0)
        with run_once(telemetry):
            # The operator's client in the foreground: the pilot answers, confirms, or calls a false alarm.
            code = subprocess.call(operator)
    if code:
        raise typer.Exit(code)


def _at_least_info(argv: list[str]) -> list[str]:
    """The command with its `--log-level` lowered to INFO if it was set above it."""
    out = list(argv)
    for i, arg in enumerate(out[:-1]):
        if arg == "--log-level" and out[i + 1].upper() not in ("DEBUG", "INFO"):
            out[i + 1] = "INFO"
    return out
