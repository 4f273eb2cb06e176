"""Every setting a composing command (`aura demo`, `aura replay`) hands its services, checked before any starts.

A service that cannot read its settings exits, is restarted by the supervisor and says why only in its log; the
command would wait on it. So the whole file (and the `AURA_<SECTION>__<KEY>` variables over it) is read here first,
and a bad one ends the command with one line.
"""

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import msgspec

from aura.common.config import BusConfig, ConfigError, config_file, load_section, read_file


def _sections() -> dict[str, type[msgspec.Struct]]:
    from aura.services.agent_a.config import AgentASettings
    from aura.services.agent_b.config import AgentBSettings
    from aura.services.detector.config import DetectorSettings
    from aura.services.gcs_bridge.config import GcsBridgeSettings
    from aura.services.memory.config import MemorySettings
    from aura.services.telemetry.config import TelemetrySettings
    from aura.services.twin.config import TwinSettings
    from aura.sim.config import SimSettings

    return {"bus": BusConfig, "telemetry": TelemetrySettings, "twin": TwinSettings, "detector": DetectorSettings,
            "agent_a": AgentASettings, "agent_b": AgentBSettings, "memory": MemorySettings,
            "gcs_bridge": GcsBridgeSettings, "sim": SimSettings}


def check_settings(file: Path | None) -> dict[str, Any]:
    """The configuration file in force (``--config``, ``AURA_CONFIG`` or ``./aura.toml``), every section of it
    checked with the environment over it; raises ConfigError naming what is wrong."""
    path = config_file(file)
    raw = read_file(path)
    known = _sections()
    unknown = sorted(set(raw) - set(known))
    if unknown:
        raise ConfigError(f"configuration file {path}: unknown section(s) {', '.join(f'[{s}]' for s in unknown)}; "
                          f"known: {', '.join(known)}")
    for section, settings_type in known.items():
        load_section(section, settings_type, file=path)
    return raw


def merged_toml(base: Mapping[str, Any], over: Mapping[str, Mapping[str, Any]]) -> str:
    """``base`` (a configuration read from TOML) with ``over``'s keys on top, as TOML again."""
    merged: dict[str, Any] = {k: dict(v) if isinstance(v, Mapping) else v for k, v in base.items()}
    for section, values in over.items():
        table = merged.setdefault(section, {})
        for key, value in values.items():
            *parents, leaf = key.split(".")
            for parent in parents:
                table = table.setdefault(parent, {})
            table[leaf] = value
            table = merged[section]
    lines: list[str] = []
    _write(lines, [], merged)
    return "\n".join(lines) + "\n"


def _write(lines: list[str], path: list[str], table: Mapping[str, Any]) -> None:
    scalars = {k: v for k, v in table.items() if not isinstance(v, Mapping)}
    if path and scalars:
        lines.append(f"[{'.'.join(path)}]")
    for key, value in scalars.items():
        # JSON's strings, numbers, booleans and arrays of them are TOML's too
        lines.append(f"{json.dumps(key)} = {json.dumps(value)}")
    for key, value in table.items():
        if isinstance(value, Mapping):
            _write(lines, [*path, json.dumps(key) if not key.isidentifier() else key], value)
