"""`aura agent-b`: not built yet."""

import typer

app = typer.Typer(help="agent-b (not built yet).", no_args_is_help=True)
