"""`aura memory`: not built yet."""

import typer

app = typer.Typer(help="memory (not built yet).", no_args_is_help=True)
