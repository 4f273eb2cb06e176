"""The `aura` command line: it only wires the services' commands together."""

import importlib
from typing import Any

import typer
import typer.core

app = typer.Typer(
    help="AURA: collaborative anomaly diagnosis for BlueROV2 / ArduSub.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
)

# (command name, module with a typer `app`). Each service owns its own sub-app.
SUB_APPS: tuple[tuple[str, str, str], ...] = (
    ("sim", "aura.sim.cli", "app"),
    ("telemetry", "aura.services.telemetry.cli", "app"),
    ("twin", "aura.services.twin.cli", "app"),
    ("detector", "aura.services.detector.cli", "app"),
    ("agent-a", "aura.services.agent_a.cli", "app"),
    ("agent-b", "aura.services.agent_b.cli", "app"),
    ("memory", "aura.services.memory.cli", "app"),
    ("knowledge", "aura.services.memory.cli", "knowledge_app"),
    ("operator", "aura.services.operator.cli", "app"),
    ("console", "aura.services.console.cli", "app"),
    ("gcs-bridge", "aura.services.gcs_bridge.cli", "app"),
)

# (command name, module, function): single commands that compose several parts.
COMMANDS: tuple[tuple[str, str, str], ...] = (
    ("demo", "aura.demo", "demo"),
    ("up", "aura.up", "up"),
    ("router", "aura.up", "router"),
    ("calibrate", "aura.calibrate", "calibrate"),
    ("calibrate-cues", "aura.calibrate_cues", "calibrate_cues"),
    ("calibrate-cases", "aura.calibrate_cases", "calibrate_cases"),
    ("replay", "aura.replay", "replay"),
    ("bench", "aura.bench", "bench"),
)


def _flags_take_no_value() -> None:
    """typer (0.29) shows ``<bool>`` beside a flag, ``--help`` included, as if it took a value: a flag shows none."""
    shown = typer.core.TyperOption.display_type_rich

    def display_type_rich(self: typer.core.TyperOption, ctx: Any) -> str | None:
        return None if self.is_flag else shown(self, ctx)

    setattr(typer.core.TyperOption, "display_type_rich", display_type_rich)  # noqa: B010 (mypy: no method assign)


def _wire() -> None:
    for name, module_name, attribute in SUB_APPS:
        module = importlib.import_module(module_name)
        app.add_typer(getattr(module, attribute), name=name)
    for name, module_name, attribute in COMMANDS:
        module = importlib.import_module(module_name)
        app.command(name)(getattr(module, attribute))


_flags_take_no_value()
_wire()


def main() -> None:
    app()
