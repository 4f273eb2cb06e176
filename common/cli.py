"""Options every command that opens a Zenoh session takes, defined once for all the services' CLIs."""

import functools
import inspect
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, TypeVar

import msgspec
import typer

from aura.common.config import BusConfig, ConfigError, load_bus, load_section
from aura.common.logs import setup_logging

S = TypeVar("S", bound=msgspec.Struct)
R = TypeVar("R")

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


# --- one set of session options, in one place: after the command that opens the session -------------------------

LOG_LEVELS = ("DEBUG", "INFO", "WARNING", "ERROR")
DEFAULT_LOG_LEVEL = "INFO"


@dataclass(frozen=True)
class Session:
    """The flags of a command that opens a Zenoh session, as the user gave them."""

    config: Path | None = None
    zenoh: Path | None = None
    connect: list[str] = field(default_factory=list)
    listen: list[str] = field(default_factory=list)
    log_level: str = DEFAULT_LOG_LEVEL

    def merged(self, outer: "Session | None") -> "Session":
        """These flags over those given before a subcommand (``aura operator --connect X sessions``)."""
        if outer is None:
            return self
        return Session(config=self.config or outer.config, zenoh=self.zenoh or outer.zenoh,
                       connect=self.connect or outer.connect, listen=self.listen or outer.listen,
                       log_level=self.log_level if self.log_level != DEFAULT_LOG_LEVEL else outer.log_level)

    def bus(self, prog: str) -> BusConfig:
        """``[bus]`` with the flags over it; a bad file or flag ends the command with one line."""
        with exit_on(prog, ConfigError):
            return bus_from_flags(self.config, self.zenoh, self.connect or None, self.listen or None)

    def setup(self, prog: str, section: str, settings_type: type[S],
              overrides: Mapping[str, Any] | None = None) -> tuple[S, BusConfig]:
        """Logging, then ``[section]`` and ``[bus]``: :func:`serve_setup` with these flags."""
        return serve_setup(prog, section, settings_type, log_level=self.log_level, config=self.config,
                           overrides=overrides or {}, zenoh=self.zenoh, connect=self.connect or None,
                           listen=self.listen or None)


def _level(value: str) -> str:
    level = value.upper()
    if level not in LOG_LEVELS:
        raise typer.BadParameter(f"{value!r} is not one of {', '.join(LOG_LEVELS)}")
    return level


_SESSION_OPTIONS: tuple[tuple[str, Any, Any], ...] = (
    ("config", Annotated[Path | None, typer.Option(
        "--config", "-c", envvar="AURA_CONFIG", show_default="./aura.toml if there",
        help="AURA's TOML configuration file.")], None),
    ("zenoh", Annotated[Path | None, typer.Option(
        "--zenoh", show_default="none", help="A Zenoh JSON5 configuration file for the session.")], None),
    ("connect", Annotated[list[str] | None, typer.Option(
        "--connect", "-e", show_default="[bus] connect",
        help="A Zenoh endpoint to connect to, e.g. tcp/192.168.2.1:7447 (repeatable).")], None),
    ("listen", Annotated[list[str] | None, typer.Option(
        "--listen", "-l", show_default="[bus] listen",
        help="A Zenoh endpoint to listen on, e.g. tcp/0.0.0.0:7447 (repeatable).")], None),
    ("log_level", Annotated[str, typer.Option(
        "--log-level", envvar="AURA_LOG_LEVEL", callback=_level, help="DEBUG, INFO, WARNING or ERROR.")],
     DEFAULT_LOG_LEVEL),
)


def session_options(func: Callable[..., R]) -> Callable[..., R]:
    """A typer command that opens a Zenoh session: it takes ``--config --zenoh --connect --listen --log-level``
    (the same options, help and defaults on every such command) and receives them as ``session: Session``."""
    signature = inspect.signature(func)
    own = [p for p in signature.parameters.values() if p.name != "session"]
    added = [inspect.Parameter(name, inspect.Parameter.KEYWORD_ONLY, default=default, annotation=annotation)
             for name, annotation, default in _SESSION_OPTIONS]

    @functools.wraps(func)
    def command(*args: Any, **kwargs: Any) -> R:
        flags = {name: kwargs.pop(name) for name, _, _ in _SESSION_OPTIONS}
        session = Session(config=flags["config"], zenoh=flags["zenoh"], connect=list(flags["connect"] or []),
                          listen=list(flags["listen"] or []), log_level=flags["log_level"])
        return func(*args, session=session, **kwargs)

    command.__signature__ = signature.replace(parameters=[*own, *added])  # type: ignore[attr-defined]
    return command
