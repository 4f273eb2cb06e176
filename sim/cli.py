"""`aura sim`: not built yet."""

import typer

app = typer.Typer(help="sim (not built yet).", no_args_is_help=True)
