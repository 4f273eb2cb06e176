"""`aura telemetry`: the vehicle's MAVLink link (or a .tlog replay) onto Zenoh (the bare command serves)."""

from typing import Annotated

import typer

from aura.common.cli import Session, session_options

app = typer.Typer(
    help="The vehicle's MAVLink link onto <root>/telemetry/real (the bare command serves).",
    invoke_without_command=True,
)


@app.callback(invoke_without_command=True)
@session_options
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
    session: Session,
) -> None:
    if ctx.invoked_subcommand is not None:
        return
    from aura.common.cli import exit_on
    from aura.common.service import shutdown_on_signals
    from aura.services.telemetry.config import TelemetrySettings, parse_replay_speed
    from aura.services.telemetry.service import LinkError, serve

    overrides = {"mavlink": mavlink, "replay_speed": replay_speed, "rate": rate, "baud": baud}
    settings, bus = session.setup("aura telemetry", "telemetry", TelemetrySettings, overrides)
    with exit_on("aura telemetry", ValueError, LinkError):  # a bad replay speed; a link that cannot open
        parse_replay_speed(settings.replay_speed)
        with shutdown_on_signals() as stop:
            serve(settings, bus, stop)


@app.command("info")
def info(
    log_file: Annotated[str, typer.Argument(help="A .tlog to summarise.")],
) -> None:
    """What a recorded log holds: the vehicle, its frame and modes, each message's rate, and bad bytes."""
    from aura.services.telemetry.service import LinkError
    from aura.services.telemetry.survey import survey

    try:
        found = survey(log_file)
    except LinkError as exc:
        typer.echo(f"aura telemetry info: {exc}", err=True)
        raise typer.Exit(2) from None
    typer.echo(found.summary())
    span, kinds, modes = found.span, found.kinds, found.modes
    if modes:
        typer.echo("modes (share of samples): " + ", ".join(f"{m} {n / sum(modes.values()):.0%}"
                                                             for m, n in modes.most_common()))
    for kind, n in kinds.most_common():
        typer.echo(f"  {kind:<40} {n:>7}  {n / span if span > 0 else 0.0:7.2f} Hz")
