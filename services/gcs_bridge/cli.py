"""`aura gcs-bridge`: AURA's anomalies and diagnoses to the pilot's ground station as MAVLink STATUSTEXT."""

from typing import Annotated

import typer

from aura.common.cli import Session, session_options

app = typer.Typer(
    help="AURA's anomalies, suspected causes and diagnoses to the pilot's ground station (QGroundControl, Cockpit) "
    "as MAVLink STATUSTEXT (the bare command serves).",
    invoke_without_command=True,
)


@app.callback(invoke_without_command=True)
@session_options
def gcs_bridge(
    ctx: typer.Context,
    *,
    mavlink: Annotated[list[str] | None, typer.Option(
        "--mavlink", show_default="udpout:127.0.0.1:14550",
        help="Where the ground station listens, as pymavlink connection strings (repeatable).")] = None,
    system_id: Annotated[int | None, typer.Option(
        "--system-id", show_default="1", help="The vehicle's MAVLink system: the ground station shows the texts "
        "under it.")] = None,
    component_id: Annotated[int | None, typer.Option(
        "--component-id", show_default="192", help="AURA's own component on that system.")] = None,
    rate: Annotated[float | None, typer.Option(
        "--rate", show_default="10", help="STATUSTEXT messages per second at most.")] = None,
    session: Session,
) -> None:
    if ctx.invoked_subcommand is not None:
        return
    from aura.common.cli import exit_on
    from aura.common.service import shutdown_on_signals
    from aura.services.gcs_bridge.config import GcsBridgeSettings
    from aura.services.gcs_bridge.service import LinkError, serve

    settings, bus = session.setup("aura gcs-bridge", "gcs_bridge", GcsBridgeSettings, {
        "mavlink": mavlink or None, "system_id": system_id, "component_id": component_id, "rate": rate})
    with exit_on("aura gcs-bridge", LinkError), shutdown_on_signals() as stop:
        serve(settings, bus, stop)
