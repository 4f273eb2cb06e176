"""Options every command that opens a Zenoh session takes, defined once for all the services' CLIs."""

from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated, Any, TypeVar

import msgspec
import typer

from aura.common.config import BusConfig, ConfigError, load_bus, load_section
from aura.common.logs import setup_logging

S = TypeVar("S", bound=msgspec.Struct)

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


@contextmanager
def exit_on(prog: str, *errors: type[Exception]) -> Iterator[None]:
    """Ends the command with one line on stderr and exit code 2 (not a traceback) on any of ``errors``."""
    try:
        yield
    except errors as exc:
        typer.echo(f"{prog}: {exc}", err=True)
        raise typer.Exit(2) from None


def serve_setup(
    prog: str,
    section: str,
    settings_type: type[S],
    *,
    log_level: str,
    config: Path | None,
    overrides: Mapping[str, Any],
    zenoh: Path | None,
    connect: list[str] | None,
    listen: list[str] | None,
) -> tuple[S, BusConfig]:
    """What a serving command does first: logging, its ``[section]`` with the flags over it, and ``[bus]``."""
    setup_logging(log_level)
    with exit_on(prog, ConfigError):
        settings = load_section(section, settings_type, file=config, overrides=overrides)
        return settings, bus_from_flags(config, zenoh, connect, listen)
