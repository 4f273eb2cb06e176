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
    params: Annotated[str | None, typer.Option(
        "--params", help="The vehicle's parameter set (bluerov2, heavy_..., or a TOML file) [default: the config's "
        "[twin] params, else bluerov2].")] = None,
    vehicle: Annotated[str | None, typer.Option(
        "--vehicle", help="A commissioned vehicle profile (`aura commission`): twin and detector load it.")] = None,
    config: ConfigOption = None,
    connect: ConnectOption = None,
    log_level: LogLevelOption = "WARNING",
) -> None:
    """Replay a recorded .tlog through telemetry, twin and detector, and talk with the agents about it."""
    from aura.common.bus import free_port, open_bus
    from aura.common.config import BusConfig
    from aura.common.logs import setup_logging
    from aura.demo import run_once, supervised, wait_alive
    from aura.up import build_commands

    setup_logging(log_level)
    if not log_file.is_file():
        raise typer.BadParameter(f"no such log file: {log_file}", param_hint="LOG_FILE")
    try:
        service_commands = edge_commands(log_file, replay_speed, params=params, vehicle=vehicle, config=config)
    except (OSError, ValueError) as exc:
        raise typer.BadParameter(str(exc), param_hint="--params") from None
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
