"""The `aura` command line: it only wires the services' commands together.

Each command's module is imported when that command runs (or shows its own help), not at start, so that
`aura --help` stays fast and library modules import what they use at the top. The listing shows each
command's one line from `COMMANDS`; `tests/cli/test_app.py` checks it against the command's own help.
"""

import importlib
from typing import Any, NamedTuple

import typer
import typer.core
from typer.core import TyperCommand, TyperGroup


class Entry(NamedTuple):
    module: str
    attribute: str  # a typer sub-app (`typer.Typer`) or a command function
    help: str  # the listing's line: the command's own help, first paragraph


# In the order `aura --help` lists them. Each service owns its own sub-app.
COMMANDS: dict[str, Entry] = {
    "demo": Entry("aura.demo", "demo",
                  "A simulated vehicle with a fault, every service, a scripted operator, and what was learned."),
    "up": Entry("aura.up", "up",
                "Run several services under one supervisor; a crashed one is restarted, Ctrl-C stops all."),
    "router": Entry("aura.up", "router", "A Zenoh router for AURA's services, for hosts without zenohd."),
    "calibrate": Entry("aura.calibrate", "calibrate",
                       "Calibrate the detector's normative residual model (mean and regularised covariance)."),
    "calibrate-cues": Entry("aura.lab.calibrate.cues", "calibrate_cues",
                            "Fit the taxonomy's cue weights to the detector's anomalies on simulated faults."),
    "calibrate-cases": Entry("aura.lab.calibrate.cases", "calibrate_cases",
                             "Measure how much a past case should count, on the anomalies of `aura calibrate-cues`' "
                             "spread or on the cases a memory holds."),
    "calibrate-alike": Entry("aura.lab.calibrate.alike", "calibrate_alike",
                             "Fit what a similarity means (the probability of a shared cause) on the spread of "
                             "`aura calibrate-cues`."),
    "replay": Entry("aura.replay", "replay",
                    "Replay a recorded .tlog through telemetry, twin and detector, and talk with the agents about it."),
    "commission": Entry("aura.commission", "commission_command",
                        "Commission a vehicle: fit its twin, model its residuals, check both, write one profile."),
    "bench": Entry("aura.lab.bench.cli", "bench", "Run a benchmark and print what it measured."),
    "sim": Entry("aura.sim.cli", "app",
                 "A simulated BlueROV2 speaking ArduSub MAVLink 2 (the bare command flies it)."),
    "telemetry": Entry("aura.services.telemetry.cli", "app",
                       "The vehicle's MAVLink link onto <root>/telemetry/real (the bare command serves)."),
    "twin": Entry("aura.services.twin.cli", "app",
                  "The digital twin: the vehicle model flown on the real vehicle's commands."),
    "detector": Entry("aura.services.detector.cli", "app",
                      "Residual statistics: twin vs vehicle onto <root>/anomaly (the bare command serves)."),
    "agent-a": Entry("aura.services.agent_a.cli", "app",
                     "Agent A: anomalies become problem characterisations, helped by past confirmed cases."),
    "agent-b": Entry("aura.services.agent_b.cli", "app",
                     "The diagnostic reasoning agent (Agent B) and its dialog sessions with the operator."),
    "memory": Entry("aura.services.memory.cli", "app",
                    "Experiential memory: operator-confirmed cases, the knowledge corpus, the session archive."),
    "knowledge": Entry("aura.services.memory.cli", "knowledge_app",
                       "The knowledge collection Agent B grounds itself in."),
    "operator": Entry("aura.services.operator.cli", "app",
                      "The operator's dialog client: sessions, hypotheses, checks, and your replies."),
    "console": Entry("aura.services.console.cli", "app",
                     "The pilot's web page: the live anomaly and its picture, Agent A's characterisation, Agent B's "
                     "hypotheses and checks as buttons, the sessions and the lessons stored."),
    "gcs-bridge": Entry("aura.services.gcs_bridge.cli", "app",
                        "AURA's anomalies, suspected causes and diagnoses to the pilot's ground station "
                        "(QGroundControl, Cockpit) as MAVLink STATUSTEXT (the bare command serves)."),
}

_SETTINGS: dict[str, Any] = {"no_args_is_help": True, "pretty_exceptions_enable": False}


def load(name: str) -> Any:
    """The click command `aura NAME` runs, built exactly as typer builds a registered one."""
    entry = COMMANDS[name]
    target = getattr(importlib.import_module(entry.module), entry.attribute)
    root = typer.Typer(**_SETTINGS)
    if isinstance(target, typer.Typer):
        root.add_typer(target, name=name)
    else:
        root.command(name)(target)
    root.callback()(_root)  # a root with a callback is a group, even around a single command
    return typer.main.get_command(root).commands[name]  # type: ignore[attr-defined]


class _Lazy(TyperGroup):
    """Lists every command from `COMMANDS` and loads one only when it is resolved to run."""

    def __init__(self, **attrs: Any) -> None:
        super().__init__(**attrs)
        self.loaded: set[str] = set()
        for name, entry in COMMANDS.items():
            self.commands.setdefault(name, TyperCommand(name, help=entry.help))

    def resolve_command(self, ctx: Any, args: list[str]) -> Any:
        name = args[0] if args else ""
        if name in COMMANDS and name not in self.loaded:
            self.commands[name] = load(name)
            self.loaded.add(name)
        return super().resolve_command(ctx, args)


def _flags_take_no_value() -> None:
    """typer (0.29) shows ``<bool>`` beside a flag, ``--help`` included, as if it took a value: a flag shows none."""
    shown = typer.core.TyperOption.display_type_rich

    def display_type_rich(self: typer.core.TyperOption, ctx: Any) -> str | None:
        return None if self.is_flag else shown(self, ctx)

    setattr(typer.core.TyperOption, "display_type_rich", display_type_rich)  # noqa: B010 (mypy: no method assign)


def _root() -> None:
    """AURA: collaborative anomaly diagnosis for BlueROV2 / ArduSub."""


_flags_take_no_value()
app = typer.Typer(help=_root.__doc__, cls=_Lazy, **_SETTINGS)
app.callback()(_root)


def main() -> None:
    from aura.standby import gate

    gate()  # a warm spare of `aura up --standby` waits here, its imports done, until it is promoted
    app()
