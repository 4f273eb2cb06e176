"""The `aura` command line: it only wires the services' commands together."""

import importlib

import typer

app = typer.Typer(
    help="AURA: collaborative anomaly diagnosis for BlueROV2 / ArduSub.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
)

# (command name, module with a typer `app`). Each service owns its own sub-app.
SUB_APPS: tuple[tuple[str, str], ...] = (
    ("sim", "aura.sim.cli"),
    ("telemetry", "aura.services.telemetry.cli"),
    ("twin", "aura.services.twin.cli"),
    ("detector", "aura.services.detector.cli"),
    ("agent-a", "aura.services.agent_a.cli"),
    ("agent-b", "aura.services.agent_b.cli"),
    ("memory", "aura.services.memory.cli"),
    ("operator", "aura.services.operator.cli"),
)


def _wire() -> None:
    for name, module_name in SUB_APPS:
        module = importlib.import_module(module_name)
        app.add_typer(module.app, name=name)


_wire()


def main() -> None:
    app()
