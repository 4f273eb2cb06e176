"""`aura detector`: not built yet."""

import typer

app = typer.Typer(help="detector (not built yet).", no_args_is_help=True)
