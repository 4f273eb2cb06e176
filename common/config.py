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
from types import UnionType
from typing import Annotated, Any, TypeVar, Union, get_args, get_origin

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
    history: Annotated[int, msgspec.Meta(ge=1, le=1000)] = 32  # events each publisher keeps for late joiners
    heartbeat_s: Annotated[float, msgspec.Meta(gt=0.0)] = 1.0  # how often an event publisher says its last seq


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


def _text_fields(settings_type: type[msgspec.Struct]) -> set[str]:
    """The settings whose type is text only (``str`` or ``str | None``): their variables stay verbatim."""
    text = set()
    for info in msgspec.structs.fields(settings_type):
        kind = info.type
        if get_origin(kind) is Annotated:
            kind = get_args(kind)[0]
        members = get_args(kind) if get_origin(kind) in (Union, UnionType) else (kind,)
        if str in members and all(m in (str, type(None)) for m in members):
            text.add(info.encode_name)
    return text


def env_overrides(
    section: str,
    environ: Mapping[str, str] | None = None,
    settings_type: type[msgspec.Struct] | None = None,
) -> dict[str, Any]:
    """``AURA_SECTION__KEY`` values read as TOML; with ``settings_type``, text settings stay verbatim.

    (So that ``AURA_BUS__VEHICLE=7`` is the vehicle id "7", not the number 7.)
    """
    env = os.environ if environ is None else environ
    prefix = f"AURA_{section.upper()}__"
    text = _text_fields(settings_type) if settings_type is not None else set()
    found = {}
    for name, value in env.items():
        if name.startswith(prefix):
            key = name[len(prefix):].lower()
            found[key] = value if key in text else _env_value(value)
    return found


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
    where = f"{path} " if path else ""
    from_file = read_file(path).get(section, {})
    if not isinstance(from_file, dict):
        raise ConfigError(f"{where}[{section}] must be a table of settings")
    values: dict[str, Any] = dict(from_file)
    env = env_overrides(section, environ, settings_type)
    values.update(env)
    values.update({k: v for k, v in (overrides or {}).items() if v is not None})
    known = {info.encode_name for info in msgspec.structs.fields(settings_type)}
    unknown = sorted(set(values) - known)
    if unknown:
        origin = [f"AURA_{section.upper()}__{k.upper()}" if k in env else k for k in unknown]
        raise ConfigError(
            f"{where}[{section}]: unknown setting {', '.join(origin)}; known: {', '.join(sorted(known))}"
        )
    try:
        return msgspec.convert(values, settings_type)
    except msgspec.ValidationError as exc:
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
