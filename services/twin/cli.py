"""`aura twin`: not built yet."""

import typer

app = typer.Typer(help="twin (not built yet).", no_args_is_help=True)
