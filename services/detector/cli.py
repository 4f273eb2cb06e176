"""`aura detector`: the statistical anomaly detector on the bus (the bare command serves).

`aura detector model [FILE]` shows what a normative model was made for and how.
"""

import logging
from pathlib import Path
from typing import Annotated

import typer

from aura.common.cli import Session, session_options

log = logging.getLogger("aura.detector")

app = typer.Typer(
    help="Residual statistics: twin vs vehicle onto <root>/anomaly (the bare command serves).",
    invoke_without_command=True,
)


@app.callback(invoke_without_command=True)
@session_options
def detector(
    ctx: typer.Context,
    *,
    model: Annotated[Path | None, typer.Option(
        "--model", show_default="the shipped one for the frame",
        help="Normative model file from `aura calibrate`.")] = None,
    frame: Annotated[str | None, typer.Option("--frame", show_default="vectored",
                                              help="vectored or vectored_6dof.")] = None,
    commissioned: Annotated[bool | None, typer.Option(
        "--commissioned", help="The twin was fitted to this vehicle (`aura twin fit`): the shipped model for "
        "fitted twins.")] = None,
    vehicle: Annotated[str | None, typer.Option(
        "--vehicle", help="A commissioned vehicle profile (`aura commission`): its model and current sensor.")] = None,
    state_file: Annotated[Path | None, typer.Option(
        "--state-file", help="Where the adapted mean and covariance survive a restart.")] = None,
    false_alarm_probability: Annotated[float | None, typer.Option(
        "--false-alarm-probability", help="Per-sample false-alarm probability of the chi-squared threshold.")] = None,
    session: Session,
) -> None:
    if ctx.invoked_subcommand is not None:
        return
    from aura.common.cli import exit_on
    from aura.common.profile import ProfileError, detector_settings, for_service
    from aura.common.service import shutdown_on_signals
    from aura.services.detector.config import DetectorSettings
    from aura.services.detector.detector import Detector
    from aura.services.detector.model import ModelError, default_model, default_model_path, load_model
    from aura.services.detector.service import serve

    overrides = {"model": str(model) if model else None, "frame": frame, "commissioned": commissioned,
                 "state_file": str(state_file) if state_file else None,
                 "false_alarm_probability": false_alarm_probability}
    with exit_on("aura detector", ProfileError, ValueError):
        profile = for_service(session.config, vehicle)
    if profile is not None:
        overrides = {**detector_settings(profile), **{k: v for k, v in overrides.items() if v is not None}}
    settings, bus = session.setup("aura detector", "detector", DetectorSettings, overrides)
    with exit_on("aura detector", ModelError, ValueError):
        twin_mode = settings.twin_mode or "pilot"
        path = settings.model or str(default_model_path(settings.frame, settings.commissioned, twin_mode))
        normative = load_model(settings.model) if settings.model else default_model(settings.frame,
                                                                                  settings.commissioned, twin_mode)
        log.info("model %s (%s; %s; frame %s, twin %s); battery current %s", path,
                 f"commissioned: vehicle {profile.profile.name}" if profile is not None else
                 "commissioned: a fitted twin" if settings.commissioned else "not commissioned: the shipped default",
                 f"made from {normative.provenance.source}", normative.frame, normative.twin_mode,
                 f"read at {settings.current_scale:g}x the T200 table" if settings.draw else "left out (draw cues off)")
        if settings.leave_out:
            log.info("not testing %s ([detector] leave_out: not known on this vehicle until it is commissioned)",
                     ", ".join(settings.leave_out))
        det = Detector(normative, settings, vehicle=bus.vehicle)
        if settings.state_file:
            det.load_state(settings.state_file)
    with shutdown_on_signals() as stop:
        serve(bus, det, stop)


@app.command("model")
def show_model(
    file: Annotated[Path | None, typer.Argument(help="A model file [default: the shipped one for --frame].")] = None,
    frame: Annotated[str, typer.Option("--frame", help="vectored or vectored_6dof.")] = "vectored",
    commissioned: Annotated[bool, typer.Option("--commissioned", help="The shipped model for fitted twins.")] = False,
) -> None:
    """What a normative model was made for (state vector, frame, twin mode, re-anchoring) and how."""
    import math

    from aura.services.detector.model import ModelError, default_model, default_model_path, load_model

    try:
        m = load_model(file) if file else default_model(frame, commissioned)
    except ModelError as exc:
        typer.echo(f"aura detector model: {exc}", err=True)
        raise typer.Exit(2) from None
    p = m.provenance
    typer.echo(f"file {file or default_model_path(frame, commissioned)}")
    typer.echo(f"frame {m.frame}; twin {m.twin_mode}; re-anchoring {m.reanchor}; shrinkage {m.shrinkage:g}")
    typer.echo(f"made from {p.source}: {p.runs} runs x {p.seconds_per_run:g} s, seed {p.seed}, {p.samples} samples, "
               f"{p.rate_hz:g} Hz, {p.created}" + (f"; logs {', '.join(p.logs)}" if p.logs else ""))
    for name, mu, row in zip(m.channels, m.mean, m.covariance, strict=True):
        std = math.sqrt(row[m.channels.index(name)])
        typer.echo(f"  {name:<12} mean {mu:+.4g}  std {std:.4g}")
