"""The `aura` command line: it only wires the services' commands together."""

import importlib

import typer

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
    ("commission", "aura.commission", "commission_command"),
    ("bench", "aura.bench", "bench"),
)


def _wire() -> None:
    for name, module_name, attribute in SUB_APPS:
        module = importlib.import_module(module_name)
        app.add_typer(getattr(module, attribute), name=name)
    for name, module_name, attribute in COMMANDS:
        module = importlib.import_module(module_name)
        app.command(name)(getattr(module, attribute))


_wire()


def main() -> None:
    app()
