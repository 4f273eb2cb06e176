"""Options every command that opens a Zenoh session takes, defined once for all the services' CLIs."""

from pathlib import Path
from typing import Annotated

import typer

from aura.common.config import BusConfig, load_bus

ConfigOption = Annotated[
    Path | None,
    typer.Option("--config", "-c", envvar="AURA_CONFIG", help="AURA's TOML configuration file."),
]
ZenohOption = Annotated[
    Path | None, typer.Option("--zenoh", help="A Zenoh JSON5 configuration file for the session.")
]
ConnectOption = Annotated[
    list[str] | None,
    typer.Option("--connect", "-e", help="A Zenoh endpoint to connect to, e.g. tcp/192.168.2.1:7447 (repeatable)."),
]
ListenOption = Annotated[
    list[str] | None,
    typer.Option("--listen", "-l", help="A Zenoh endpoint to listen on, e.g. tcp/0.0.0.0:7447 (repeatable)."),
]
LogLevelOption = Annotated[str, typer.Option("--log-level", envvar="AURA_LOG_LEVEL", help="DEBUG, INFO, WARNING.")]


def bus_from_flags(
    config: Path | None, zenoh: Path | None, connect: list[str] | None, listen: list[str] | None
) -> BusConfig:
    return load_bus(config, zenoh=str(zenoh) if zenoh else None, connect=connect, listen=listen)
