"""`aura twin`: the digital twin (the bare command serves); `aura twin fit LOG...` identifies parameters."""

from pathlib import Path
from typing import Annotated

import typer

from aura.common.cli import ConfigOption, LogLevelOption, Session, session_options

app = typer.Typer(help="The digital twin: the vehicle model flown on the real vehicle's commands.")

ParamsOption = Annotated[
    str | None,
    typer.Option("--params", show_default="bluerov2",
                 help="Parameter set: bluerov2, heavy_vonbenzon2022, heavy_wu2018, or a TOML file."),
]
InputOption = Annotated[
    str | None, typer.Option("--input", show_default="pilot",
                             help="pilot (controller on the pilot's commands) or servo (real outputs).")
]
FrameOption = Annotated[
    str | None, typer.Option("--frame", show_default="the parameter set's",
                             help="vectored or vectored_6dof (checked against --params).")
]
PeriodOption = Annotated[
    float | None, typer.Option("--reanchor-period", show_default="10",
                               help="Seconds of vehicle time between re-anchors (0: never).")
]


@app.callback(invoke_without_command=True)
@session_options
def main(  # noqa: PLR0917 (a typer command: one parameter per option)
    ctx: typer.Context,
    params: ParamsOption = None,
    input_mode: InputOption = None,
    frame: FrameOption = None,
    reanchor_period: PeriodOption = None,
    profile_name: Annotated[str | None, typer.Option(
        "--vehicle", help="A commissioned vehicle profile (`aura commission`): its parameters and drive.")] = None,
    *,
    session: Session,
) -> None:
    """Serve: predict every sample of <root>/telemetry/real on <root>/telemetry/twin."""
    if ctx.invoked_subcommand is not None:
        return
    from aura.common.cli import exit_on
    from aura.common.config import ConfigError
    from aura.common.profile import ProfileError, for_service
    from aura.common.service import shutdown_on_signals
    from aura.common.vehicle import load_params
    from aura.services.twin.config import TwinSettings
    from aura.services.twin.service import serve

    flags = {"params": params, "input": input_mode, "frame": frame, "reanchor_period": reanchor_period}
    with exit_on("aura twin", ConfigError, ProfileError):
        profile = for_service(session.config, profile_name)
    if profile is not None:
        flags = {**profile.twin_settings(), **{k: v for k, v in flags.items() if v is not None}}
    settings, bus = session.setup("aura twin", "twin", TwinSettings, flags)
    with exit_on("aura twin", ValueError):  # ConfigError and bad parameter files alike
        vehicle = load_params(settings.params)
        if settings.frame is not None and settings.frame != vehicle.frame:
            raise ConfigError(f"[twin] frame {settings.frame} but parameter set {vehicle.name} is {vehicle.frame}")
    with shutdown_on_signals() as stop:
        serve(bus, settings, vehicle, stop)


@app.command("fit")
def fit_command(  # noqa: PLR0917 (a typer command: one parameter per option)
    logs: Annotated[list[Path], typer.Argument(help="Recorded .tlog files of the vehicle.")],
    params: ParamsOption = None,
    out: Annotated[Path, typer.Option("--out", "-o", help="Where to write the fitted parameter file.")] = Path(
        "fitted.toml"
    ),
    holdout: Annotated[float, typer.Option("--holdout", help="Fraction of each log kept out of the fit.")] = 0.3,
    knobs: Annotated[str | None, typer.Option("--knobs", help="Comma-separated knobs to fit (default: all).")] = None,
    max_evaluations: Annotated[int, typer.Option("--max-evaluations", help="Twin runs the fit may take.")] = 200,
    horizon: Annotated[
        float, typer.Option("--horizon", help="Seconds of free prediction between re-anchors in the fit.")
    ] = 5.0,
    config: ConfigOption = None,
    log_level: LogLevelOption = "INFO",
) -> None:
    """Identify damping, added-mass and thrust scales, buoyancy and CoM offset from logs by least squares."""
    from aura.common.config import load_section
    from aura.common.logs import setup_logging
    from aura.common.vehicle import load_params
    from aura.services.twin.config import TwinSettings
    from aura.services.twin.fit import DEFAULT_KNOBS, FitError, fit_logs

    setup_logging(log_level)
    try:
        settings = load_section("twin", TwinSettings, file=config, overrides={"params": params})
        start = load_params(settings.params)
        chosen = [k.strip() for k in knobs.split(",") if k.strip()] if knobs else list(DEFAULT_KNOBS)
        report = fit_logs([str(p) for p in logs], start, holdout=holdout, settings=settings, knobs=chosen,
                          max_evaluations=max_evaluations, horizon=horizon)
    except (ValueError, FitError, OSError) as exc:
        typer.echo(f"aura twin fit: {exc}", err=True)
        raise typer.Exit(2) from None
    report.params.save(out)
    typer.echo(report.summary())
    typer.echo(f"wrote {out}")
