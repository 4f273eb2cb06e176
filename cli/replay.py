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


def replay(
    log_file: Annotated[Path, typer.Argument(help="A MAVLink telemetry log (.tlog) of a past dive.")],
    replay_speed: Annotated[str, typer.Option("--replay-speed", help="N times real time, or max.")] = "1",
    config: ConfigOption = None,
    connect: ConnectOption = None,
    log_level: LogLevelOption = "WARNING",
) -> None:
    """Replay a recorded .tlog through telemetry, twin and detector, and talk with the agents about it."""
    from aura.common.logs import setup_logging
    from aura.demo import free_port, supervised
    from aura.up import build_commands

    setup_logging(log_level)
    if not log_file.is_file():
        raise typer.BadParameter(f"no such log file: {log_file}", param_hint="LOG_FILE")
    telemetry = ("telemetry", "--mavlink", str(log_file.resolve()), "--replay-speed", replay_speed)
    service_commands = {name: (name,) for name in (*EDGE, *HOST)} | {"telemetry": telemetry}
    if connect:
        # The topside runs elsewhere: only the vehicle side here, joining the given endpoints.
        commands = build_commands(EDGE, config=config, connect=connect, log_level=log_level,
                                  service_commands=service_commands)
    else:
        hub = f"tcp/127.0.0.1:{free_port()}"
        commands = build_commands((*EDGE, *HOST), config=config, listen=[hub], log_level=log_level,
                                  service_commands=service_commands)
        connect = [hub]
    operator = [sys.executable, "-m", "aura", "operator", *(f for e in connect for f in ("--connect", e))]
    if config:
        operator += ["--config", str(config)]
    with supervised(commands):
        # The operator's client in the foreground: the pilot answers, confirms, or calls a false alarm.
        code = subprocess.call(operator)
    if code:
        raise typer.Exit(code)
