"""`aura operator`: not built yet."""

import typer

app = typer.Typer(help="operator (not built yet).", no_args_is_help=True)
