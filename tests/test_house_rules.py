"""The house rules, read off the source with `ast`: no service imports another service; domain modules never
import zenoh (only the bus adapters and the command-line wiring do); services and `common/` never import the
lab; `common/` imports nothing of the simulator; the reasoning imports no service."""

import ast
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# folder -> the dotted package it is installed as (pyproject's [tool.setuptools.package-dir])
PACKAGES = {"cli": "aura", "common": "aura.common", "lab": "aura.lab", "reasoning": "aura.reasoning",
            "services": "aura.services", "sim": "aura.sim"}
# The bus adapters that may import zenoh; besides them, the CLI wiring (cli/, services/*/cli.py) and the lab.
ZENOH_ADAPTERS = {"common/bus.py", "common/delivery.py", "services/operator/client.py"}


def sources() -> Iterator[Path]:
    for folder in PACKAGES:
        yield from sorted((ROOT / folder).rglob("*.py"))


def imported(path: Path) -> set[str]:
    """Every module the file imports, at the top or inside a function, as an absolute dotted name."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module is not None and node.level == 0:
            names.add(node.module)
            names.update(f"{node.module}.{alias.name}" for alias in node.names)
    return names


def rel(path: Path) -> str:
    return path.relative_to(ROOT).as_posix()


def violations(path: Path, names: set[str]) -> list[str]:
    where = rel(path)
    parts = where.split("/")
    found = []
    if parts[0] == "services" and len(parts) > 2:
        own = f"aura.services.{parts[1]}"
        others = {n for n in names if n.startswith("aura.services.") and not (n == own or n.startswith(own + "."))}
        found += [f"{where}: a service imports another service ({n})" for n in sorted(others)]
    zenoh = any(n == "zenoh" or n.startswith("zenoh.") for n in names)
    wiring = parts[0] in ("cli", "lab") or parts[-1] in ("service.py", "cli.py") or where in ZENOH_ADAPTERS
    if zenoh and not wiring:
        found.append(f"{where}: a domain module imports zenoh (only service.py, the bus adapters and the CLI may)")
    if parts[0] in ("services", "common", "reasoning", "sim"):
        found += [f"{where}: imports the lab ({n})" for n in sorted(names)
                  if n == "aura.lab" or n.startswith("aura.lab.")]
    if parts[0] in ("common", "reasoning"):
        found += [f"{where}: imports the simulator ({n})" for n in sorted(names)
                  if n == "aura.sim" or n.startswith("aura.sim.")]
    if parts[0] in ("common", "reasoning"):
        found += [f"{where}: imports a service ({n})" for n in sorted(names) if n.startswith("aura.services.")]
    return found


def test_the_layout_keeps_the_house_rules() -> None:
    found = [v for path in sources() for v in violations(path, imported(path))]
    assert found == []


@pytest.mark.parametrize(("where", "names", "rule"), [
    ("services/twin/core.py", {"aura.services.detector.model"}, "another service"),
    ("services/twin/core.py", {"zenoh"}, "imports zenoh"),
    ("common/taxonomy.py", {"aura.lab.fakes.samples"}, "the lab"),
    ("common/vehicle/model.py", {"aura.sim.faults"}, "the simulator"),
    ("reasoning/cases.py", {"aura.services.memory.store"}, "a service"),
])
def test_each_rule_catches_what_it_forbids(where: str, names: set[str], rule: str) -> None:
    assert any(rule in v for v in violations(ROOT / where, names))
    assert violations(ROOT / "services/twin/service.py", {"zenoh", "aura.services.twin.core"}) == []


def test_the_folders_are_the_packages_pyproject_installs() -> None:
    import tomllib

    config = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["tool"]["setuptools"]
    assert {folder: config["package-dir"][name] for folder, name in PACKAGES.items()} == {f: f for f in PACKAGES}
    listed = set(config["packages"])
    for folder, name in PACKAGES.items():
        for init in (ROOT / folder).rglob("__init__.py"):
            sub = init.parent.relative_to(ROOT / folder).parts
            assert ".".join((name, *sub)) in listed, f"{rel(init.parent)} is not in pyproject's packages"
