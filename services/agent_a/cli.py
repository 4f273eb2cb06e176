"""`aura agent-a`: not built yet."""

import typer

app = typer.Typer(help="agent-a (not built yet).", no_args_is_help=True)
