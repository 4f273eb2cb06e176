"""Configuration: one TOML file with every setting, ``AURA_*`` variables above it, flags above those.

Each service defines its own settings as a msgspec Struct and loads its section once, in its entry
point, with :func:`load_section`. A setting ``key`` of section ``[twin]`` is overridden by the
variable ``AURA_TWIN__KEY`` (values are read as TOML, so ``true``, ``2.5`` and ``["a", "b"]`` work) and
by the command's own flag. The Zenoh part of a session is Zenoh's own JSON5 file (``[bus] zenoh``).
"""

import os
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

import msgspec

CONFIG_ENV = "AURA_CONFIG"
DEFAULT_CONFIG_FILE = "aura.toml"

S = TypeVar("S", bound=msgspec.Struct)


class ConfigError(ValueError):
    """A configuration that cannot be used; the message names the file, section and setting."""


class BusConfig(msgspec.Struct, kw_only=True, forbid_unknown_fields=True):
    zenoh: str | None = None  # a Zenoh JSON5 configuration file
    mode: str | None = None  # "peer" or "client"; Zenoh's default (peer) when unset
    connect: list[str] = []
    listen: list[str] = []
    scouting: bool = False  # multicast scouting stays off unless asked for
    root: str = "aura"
    vehicle: str = "rov1"


def config_file(explicit: str | Path | None, environ: Mapping[str, str] | None = None) -> Path | None:
    """The configuration file in force: the flag, else ``AURA_CONFIG``, else ``./aura.toml`` if present."""
    env = os.environ if environ is None else environ
    if explicit:
        return Path(explicit)
    if env.get(CONFIG_ENV):
        return Path(env[CONFIG_ENV])
    local = Path(DEFAULT_CONFIG_FILE)
    return local if local.is_file() else None


def read_file(path: Path | None) -> dict[str, Any]:
    if path is None:
        return {}
    try:
        with path.open("rb") as handle:
            return tomllib.load(handle)
    except FileNotFoundError:
        raise ConfigError(f"configuration file {path} does not exist") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"configuration file {path} is not valid TOML: {exc}") from None


def _env_value(raw: str) -> Any:
    try:
        return tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        return raw


def env_overrides(section: str, environ: Mapping[str, str] | None = None) -> dict[str, Any]:
    env = os.environ if environ is None else environ
    prefix = f"AURA_{section.upper()}__"
    return {name[len(prefix):].lower(): _env_value(value) for name, value in env.items()
            if name.startswith(prefix)}


def load_section(
    section: str,
    settings_type: type[S],
    *,
    file: str | Path | None = None,
    overrides: Mapping[str, Any] | None = None,
    environ: Mapping[str, str] | None = None,
) -> S:
    """Settings of one ``[section]``: defaults < file < ``AURA_SECTION__KEY`` < ``overrides`` (flags).

    Overrides whose value is None (a flag not given) are ignored.
    """
    path = config_file(file, environ)
    values: dict[str, Any] = dict(read_file(path).get(section, {}))
    values.update(env_overrides(section, environ))
    values.update({k: v for k, v in (overrides or {}).items() if v is not None})
    try:
        return msgspec.convert(values, settings_type)
    except msgspec.ValidationError as exc:
        where = f"{path} " if path else ""
        raise ConfigError(f"{where}[{section}]: {exc}") from None


def load_bus(
    file: str | Path | None = None,
    *,
    zenoh: str | None = None,
    connect: list[str] | None = None,
    listen: list[str] | None = None,
    environ: Mapping[str, str] | None = None,
) -> BusConfig:
    """The ``[bus]`` section with the ``--zenoh``, ``--connect`` and ``--listen`` flags on top."""
    return load_section(
        "bus",
        BusConfig,
        file=file,
        overrides={"zenoh": zenoh, "connect": connect or None, "listen": listen or None},
        environ=environ,
    )
