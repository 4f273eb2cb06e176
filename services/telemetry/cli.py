"""`aura telemetry`: not built yet."""

import typer

app = typer.Typer(help="telemetry (not built yet).", no_args_is_help=True)
