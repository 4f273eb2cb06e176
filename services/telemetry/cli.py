"""`aura telemetry`: the vehicle's MAVLink link (or a .tlog replay) onto Zenoh (the bare command serves)."""

from typing import Annotated

import typer

from aura.common.cli import ConfigOption, ConnectOption, ListenOption, LogLevelOption, ZenohOption

app = typer.Typer(
    help="The vehicle's MAVLink link onto <root>/telemetry/real (the bare command serves).",
    invoke_without_command=True,
)


@app.callback(invoke_without_command=True)
def telemetry(
    ctx: typer.Context,
    *,
    mavlink: Annotated[str | None, typer.Option(
        "--mavlink", help="pymavlink connection string: udpin:, udpout:, tcp:, a serial device or a .tlog "
        "(default udpin:0.0.0.0:14550).")] = None,
    replay_speed: Annotated[str | None, typer.Option(
        "--replay-speed", help="A .tlog replayed N times real time, or max (default 1).")] = None,
    rate: Annotated[float | None, typer.Option("--rate", help="Samples per second of vehicle time (default 10).")
                    ] = None,
    baud: Annotated[int | None, typer.Option("--baud", help="Serial links only.")] = None,
    config: ConfigOption = None,
    zenoh: ZenohOption = None,
    connect: ConnectOption = None,
    listen: ListenOption = None,
    log_level: LogLevelOption = "INFO",
) -> None:
    if ctx.invoked_subcommand is not None:
        return
    from aura.common.cli import bus_from_flags
    from aura.common.config import ConfigError, load_section
    from aura.common.logs import setup_logging
    from aura.common.service import shutdown_on_signals
    from aura.services.telemetry.config import TelemetrySettings, parse_replay_speed
    from aura.services.telemetry.service import LinkError, serve

    setup_logging(log_level.upper())
    overrides = {"mavlink": mavlink, "replay_speed": replay_speed, "rate": rate, "baud": baud}
    try:
        settings = load_section("telemetry", TelemetrySettings, file=config, overrides=overrides)
        parse_replay_speed(settings.replay_speed)
        bus = bus_from_flags(config, zenoh, connect, listen)
        with shutdown_on_signals() as stop:
            serve(settings, bus, stop)
    except (ConfigError, ValueError, LinkError) as exc:
        typer.echo(f"aura telemetry: {exc}", err=True)
        raise typer.Exit(2) from None
