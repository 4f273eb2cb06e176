"""The `aura` command line: it only wires the services' commands together."""

import typer

app = typer.Typer(help="AURA: collaborative anomaly diagnosis for BlueROV2 / ArduSub.", no_args_is_help=True)


def main() -> None:
    app()
