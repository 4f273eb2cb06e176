"""`aura bench NAME`: every benchmark the project keeps, as a table for people or one JSON object.

Each benchmark is a module with `run(quick: bool, seed: int)` returning a TypedDict (those in COMMISSIONED also take
`commissioned=True`, those in ADAPTED `adapted=True`); this module only finds it, runs it and prints what it
measured.
"""

import importlib
import json
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Annotated, Any

import typer

# name -> modules whose `run` results are merged (agents: both agents' figures in one object).
BENCHES: dict[str, tuple[str, ...]] = {
    "telemetry": ("aura.lab.bench.telemetry",),
    "twin": ("aura.lab.bench.twin",),
    "detect": ("aura.lab.bench.detect",),
    "memory": ("aura.lab.bench.memory",),
    "agents": ("aura.lab.bench.agent_a", "aura.lab.bench.agent_b"),
    "paper": ("aura.lab.bench.paper",),
    "demo": ("aura.lab.bench.demo",),
    "learning": ("aura.lab.bench.learning",),
    "logs": ("aura.lab.bench.logs",),
    "reliability": ("aura.lab.bench.reliability",),
}

# The benches that can run on vehicles commissioned first (twins fitted to their nominal logs).
COMMISSIONED = ("detect", "paper")
# The benches that can run on vehicles whose detector adapted in a marked-nominal dive first.
ADAPTED = ("detect",)

Runner = Callable[..., Mapping[str, object]]


def runners(name: str) -> list[Runner]:
    if name not in BENCHES:
        raise typer.BadParameter(f"unknown benchmark {name!r}; choose one of: {', '.join(BENCHES)}")
    found: list[Runner] = []
    for module_name in BENCHES[name]:
        module = importlib.import_module(module_name)
        found.append(module.run)
    return found


def measure(name: str, quick: bool, seed: int, commissioned: bool = False, adapted: bool = False) -> dict[str, Any]:
    if commissioned and name not in COMMISSIONED:
        raise typer.BadParameter(f"--commissioned belongs to {' and '.join(COMMISSIONED)}")
    if adapted and name not in ADAPTED:
        raise typer.BadParameter(f"--adapted belongs to {' and '.join(ADAPTED)}")
    options = {k: True for k, on in (("commissioned", commissioned), ("adapted", adapted)) if on}
    result: dict[str, Any] = {"bench": name, "quick": quick, "seed": seed, **options}
    for run in runners(name):
        result.update(run(quick, seed, **options))
    return result


def measure_paper(quick: bool, seed: int, scenarios: Path | None, llm: str, ollama_host: str | None, *,
                  commissioned: bool = False) -> dict[str, Any]:
    from aura.lab.bench.paper import LLMChoice, run

    if llm not in ("rules", "ollama"):
        raise typer.BadParameter(f"--llm must be rules or ollama, not {llm!r}")
    if scenarios is not None and not scenarios.is_file():
        raise typer.BadParameter(f"no scenario file at {scenarios}", param_hint="--scenarios")
    choice = LLMChoice(backend="ollama" if llm == "ollama" else "rules", host=ollama_host)
    return {"bench": "paper", "quick": quick, "seed": seed,
            **run(quick, seed, scenarios, choice, commissioned=commissioned)}


def measure_logs(quick: bool, folder: Path | None, commission: str | None, shipped: bool,
                 profiles: Path | None = None) -> dict[str, Any]:
    from aura.lab.bench.logs import RecordingError, run

    names = [n.strip() for n in commission.split(",") if n.strip()] if commission else None
    try:
        return {"bench": "logs", "quick": quick, **run(quick, 0, folder, commission=names, shipped_only=shipped,
                                                       profiles=profiles)}
    except RecordingError as exc:
        raise typer.BadParameter(str(exc)) from None


def flatten(data: Mapping[str, Any], prefix: str = "") -> list[tuple[str, str]]:
    """Nested figures as (dotted name, value) rows for the table."""
    rows: list[tuple[str, str]] = []
    for key, value in data.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            rows.extend(flatten(value, f"{name}."))
        elif isinstance(value, float):
            rows.append((name, f"{value:.4g}"))
        elif isinstance(value, list) and len(value) > 8:
            rows.append((name, f"[{len(value)} values]"))
        else:
            rows.append((name, str(value)))
    return rows


def bench(  # noqa: PLR0917 (a typer command: one parameter per option)
    name: Annotated[str, typer.Argument(help=f"One of: {', '.join(BENCHES)}.")],
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object instead of a table.")] = False,
    quick: Annotated[bool, typer.Option("--quick", help="A reduced run (for smoke tests).")] = False,
    seed: Annotated[int, typer.Option("--seed", help="Seed of the benchmark's scenarios.")] = 1000,
    scenarios: Annotated[
        Path | None, typer.Option("--scenarios", help="paper: a TOML file of priming and validation faults.")
    ] = None,
    llm: Annotated[str, typer.Option("--llm", help="paper: the agents' backend, rules or ollama.")] = "rules",
    ollama_host: Annotated[
        str | None, typer.Option("--ollama-host", envvar="OLLAMA_HOST", help="paper: the Ollama server.")
    ] = None,
    commissioned: Annotated[bool, typer.Option(
        "--commissioned", help="detect, paper: on vehicles commissioned first (detect: each by `aura commission` on "
        "ten minutes of each profile's nominal dive, the minutes it asks for, scored with its profile beside the "
        "shipped twin, at the smallest magnitudes; paper: each twin fitted to two minutes of each profile of its "
        "vehicle's nominal running, the detector on the model for fitted twins).")] = False,
    adapted: Annotated[bool, typer.Option(
        "--adapted", help="detect: on vehicles whose detector adapted first in a dive the operator marked nominal "
        "(every profile for two minutes, each event marked a false alarm).")] = False,
    folder: Annotated[Path | None, typer.Argument(
        help="logs: the folder of .tlog recordings with their sidecars [default: the development set].")] = None,
    commission: Annotated[str | None, typer.Option(
        "--commission", help="logs: the nominal recordings to commission on, comma-separated [default: all].")] = None,
    shipped: Annotated[bool, typer.Option("--shipped", help="logs: out of the box only, no commissioning.")] = False,
    profiles: Annotated[Path | None, typer.Option(
        "--profiles", help="logs: keep the profiles commissioned here; reuse those made from the same logs.")] = None,
) -> None:
    """Run a benchmark and print what it measured."""
    if name != "paper" and (scenarios or llm != "rules"):
        raise typer.BadParameter("--scenarios and --llm belong to `aura bench paper`")
    if name != "logs" and (folder or commission or shipped or profiles):
        raise typer.BadParameter("a folder, --commission, --shipped and --profiles belong to `aura bench logs`")
    if name == "logs":
        result = measure_logs(quick, folder, commission, shipped, profiles)
    else:
        result = (measure_paper(quick, seed, scenarios, llm, ollama_host, commissioned=commissioned)
                  if name == "paper" else measure(name, quick, seed, commissioned, adapted))
    if as_json:
        typer.echo(json.dumps(result, default=str))
        return
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"aura bench {name}" + (" (quick)" if quick else ""))
    table.add_column("figure")
    table.add_column("value", justify="right")
    for row in flatten(result):
        table.add_row(*row)
    Console().print(table)
