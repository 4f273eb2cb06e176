"""`aura sim`: a simulated BlueROV2 (or BlueROV2 Heavy) that speaks ArduSub's MAVLink 2 over UDP."""

from typing import Annotated

import typer

from aura.common.cli import ConfigOption, LogLevelOption

app = typer.Typer(
    help="A simulated BlueROV2 speaking ArduSub MAVLink 2 (the bare command flies it).",
    invoke_without_command=True,
)


@app.callback(invoke_without_command=True)
def sim(
    ctx: typer.Context,
    *,
    mavlink: Annotated[str | None, typer.Option(
        "--mavlink", help="pymavlink connection string (default udpout:127.0.0.1:14550).")] = None,
    frame: Annotated[str | None, typer.Option(
        "--frame", help="vectored (BlueROV2, 6 thrusters) or vectored_6dof (Heavy, 8).")] = None,
    params: Annotated[str | None, typer.Option(
        "--params", help="A built-in parameter set (bluerov2, heavy_vonbenzon2022, heavy_wu2018) or a TOML file.")
    ] = None,
    profile: Annotated[str | None, typer.Option(
        "--profile", help="Scripted pilot: hover, descend, yaw, transit, mission; none: a ground station flies.")
    ] = None,
    fault: Annotated[list[str] | None, typer.Option(
        "--fault", help="NAME[:key=value,...], in the taxonomy or not (repeatable); `aura sim faults` lists them.")
    ] = None,
    fault_at: Annotated[float | None, typer.Option("--fault-at", help="Fault onset, s of vehicle time.")] = None,
    seed: Annotated[int | None, typer.Option("--seed", help="Makes a run repeatable.")] = None,
    duration: Annotated[float | None, typer.Option("--duration", help="s of vehicle time, then stop.")] = None,
    speed: Annotated[str | None, typer.Option("--speed", help="N times real time, or max.")] = None,
    nominal_vehicle: Annotated[bool | None, typer.Option(
        "--nominal-vehicle/--randomised-vehicle",
        help="Fly the parameter set as it is, or a randomised vehicle (the sim-to-real gap, the default).")
    ] = None,
    tlog: Annotated[str | None, typer.Option(
        "--tlog", help="Also record the link in this .tlog (stamped on vehicle time, for replays).")] = None,
    config: ConfigOption = None,
    log_level: LogLevelOption = "INFO",
) -> None:
    if ctx.invoked_subcommand is not None:
        return
    from aura.common.cli import exit_on
    from aura.common.config import load_section
    from aura.common.logs import setup_logging
    from aura.common.service import shutdown_on_signals
    from aura.sim.config import SimSettings, parse_speed

    setup_logging(log_level.upper())
    overrides = {"mavlink": mavlink, "frame": frame, "params": params, "profile": profile, "faults": fault or None,
                 "fault_at": fault_at, "seed": seed, "duration": duration, "speed": speed,
                 "nominal_vehicle": nominal_vehicle, "tlog": tlog}  # fmt: skip
    with exit_on("aura sim", ValueError):  # ConfigError and bad speeds alike
        settings = load_section("sim", SimSettings, file=config, overrides=overrides)
        parse_speed(settings.speed)
        from aura.sim.run import build, serve

        built = build(settings)
    with shutdown_on_signals() as stop:
        serve(settings, stop, built)


@app.command("faults")
def faults() -> None:
    """The faults `--fault` can inject, with their parameters and defaults."""
    from aura.sim.faults import FAULT_PARAMETERS, OUTSIDE_TAXONOMY

    for name, parameters in FAULT_PARAMETERS.items():
        args = ",".join(f"{k}={'<required>' if v is None else v}" for k, v in parameters.items())
        outside = "  (not in the taxonomy: a cause for the operator to name)" if name in OUTSIDE_TAXONOMY else ""
        typer.echo(f"{name}:{args}{outside}")


@app.command("profiles")
def profiles() -> None:
    """The scripted pilots `--profile` can fly."""
    from aura.sim.pilot import PROFILES

    for name in PROFILES:
        typer.echo(name)
