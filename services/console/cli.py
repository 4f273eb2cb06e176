"""`aura console`: the pilot's web page, served locally, on the same keys as `aura operator`."""

from typing import Annotated

import typer

from aura.common.cli import Session, session_options

app = typer.Typer(help="The pilot's web page: the live anomaly and its picture, Agent A's characterisation, "
                       "Agent B's hypotheses and checks as buttons, the sessions and the lessons stored.")

HostOption = Annotated[str | None, typer.Option(
    "--host", help="Address to serve the page on; setting console.host. \\[default: 127.0.0.1, this machine only]")]
PortOption = Annotated[int | None, typer.Option(
    "--port", help="Port of the page (0: any free one); setting console.port. \\[default: 8470]")]


@app.callback(invoke_without_command=True)
@session_options
def main(
    ctx: typer.Context,
    host: HostOption = None,
    port: PortOption = None,
    *,
    session: Session,
) -> None:
    """Serve the page: open http://127.0.0.1:8470/ in a browser on this machine."""
    if ctx.invoked_subcommand is not None:
        return
    from aura.common.service import shutdown_on_signals
    from aura.services.console.config import ConsoleSettings
    from aura.services.console.service import serve

    settings, bus = session.setup("aura console", "console", ConsoleSettings, {"host": host, "port": port})
    try:
        with shutdown_on_signals() as stop:
            serve(settings, bus, stop)
    except OSError as exc:
        typer.echo(f"aura console: cannot serve the page on {settings.host}:{settings.port}: {exc}", err=True)
        raise typer.Exit(2) from None
