"""`aura bench demo`: how long `aura demo` takes, and the README's two set-up commands on a fresh clone.

The demo runs as `aura demo` runs it (every service its own process, the simulator at speed 4), with its
console sent to a buffer; the figures are its wall time and each dive's seconds and operator turns.
Outside --quick, and when run from a git checkout of the project, it also clones the checkout's HEAD into
a temporary folder and times the README's two commands there, as a newcomer would type them:
``python3 -m venv .venv && .venv/bin/pip install .``, then ``.venv/bin/aura demo``, with pip's cache off
(a fresh machine has none) and its index settings as they are.
"""

import io
import os
import subprocess
import sys
import tempfile
import time
import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import NotRequired, TypedDict

from aura.demo import Console, DiveResult, run_demo

PROJECT = "aura-rov"  # the distribution name in pyproject.toml: the checkout must be this project's
INSTALL_TIMEOUT_S = 900.0
DEMO_TIMEOUT_S = 600.0
INSTALL = "python3 -m venv .venv && .venv/bin/pip install ."  # the README's words


class FreshRunError(RuntimeError):
    """A step of the fresh clone's set-up failed; the message holds the step and its output's tail."""


def checkout_root(start: Path) -> Path | None:
    """The top of the git checkout of this project that holds ``start``, or None."""
    try:
        found = subprocess.run(["git", "-C", str(start), "rev-parse", "--show-toplevel"], capture_output=True,
                               text=True, timeout=10, check=False)
    except (OSError, subprocess.TimeoutExpired):
        return None
    if found.returncode != 0:
        return None
    root = Path(found.stdout.strip())
    try:
        project = tomllib.loads((root / "pyproject.toml").read_text(encoding="utf-8")).get("project", {})
    except (OSError, tomllib.TOMLDecodeError):
        return None
    return root if project.get("name") == PROJECT else None


def _timed(step: str, argv: Sequence[str], cwd: Path, timeout: float, env: Mapping[str, str] | None = None) -> float:
    started = time.perf_counter()
    try:
        done = subprocess.run(list(argv), cwd=cwd, capture_output=True, text=True, timeout=timeout, check=False,
                              env=dict(env) if env is not None else None)
    except subprocess.TimeoutExpired:
        raise FreshRunError(f"{step}: no end after {timeout:.0f} s") from None
    if done.returncode != 0:
        lines = (done.stderr.strip() or done.stdout.strip()).splitlines()
        # pip buries its reason in a subprocess's traceback: the lines that say "error" tell it
        telling = [line.strip() for line in lines if "error" in line.lower()][:6] or lines[-10:]
        raise FreshRunError(f"{step}: exit status {done.returncode}\n" + "\n".join(telling))
    return time.perf_counter() - started


class FreshSetup(TypedDict):
    install_s: float
    demo_s: float
    total_s: float


class DiveFigures(TypedDict):
    title: str
    seconds: float
    turns: int
    diagnosis: str | None
    stored: bool
    agent_a_suspected: str | None
    cases_retrieved: list[str]
    case_stored: str | None


class DemoFigures(TypedDict):
    """What `aura bench demo` measures; `fresh` in a full run only ({"skipped": why} or {"error": what} if untimed)."""

    demo_s: float
    dives: list[DiveFigures]
    learned: bool
    fresh: NotRequired[FreshSetup | dict[str, str]]


def fresh_setup(root: Path, workdir: Path) -> FreshSetup:
    """Clone ``root``'s HEAD under ``workdir`` and time the README's install command, then its demo command."""
    clone = workdir / "aura"
    _timed("git clone", ["git", "clone", "-q", str(root), str(clone)], workdir, 120.0)
    # A fresh machine has no pip cache: every wheel comes from the index.
    install = _timed("install", ["sh", "-c", INSTALL], clone, INSTALL_TIMEOUT_S,
                     env={**os.environ, "PIP_NO_CACHE_DIR": "1"})
    demo = _timed("aura demo", [".venv/bin/aura", "demo", "--data-dir", str(workdir / "demo")], clone,
                  DEMO_TIMEOUT_S)
    return {"install_s": round(install, 1), "demo_s": round(demo, 1), "total_s": round(install + demo, 1)}


def dive_figures(results: Sequence[DiveResult]) -> list[DiveFigures]:
    """What each dive showed: its cause as diagnosed, the turns it took, and the past cases Agent A used."""
    figures: list[DiveFigures] = []
    for result in results:
        root = result.diagnosis.root_cause if result.diagnosis else None
        suspected = result.characterisation.suspected if result.characterisation else None
        figures.append({
            "title": result.dive.title, "seconds": round(result.seconds, 1), "turns": result.turns,
            "diagnosis": root.label if root else None, "stored": result.ack is not None,
            "agent_a_suspected": suspected.label if suspected else None,
            "cases_retrieved": [c.case_id for c in result.characterisation.retrieved] if result.characterisation
            else [],
            "case_stored": result.ack.case_id if result.ack else None,
        })
    return figures


def run(quick: bool, seed: int) -> DemoFigures:
    del seed  # the demo's dives carry their own seeds
    print("bench demo: running aura demo, both dives", file=sys.stderr)
    with tempfile.TemporaryDirectory(prefix="aura-bench-demo-") as tmp:
        started = time.perf_counter()
        results = run_demo(Path(tmp), console=Console(file=io.StringIO()))
        seconds = time.perf_counter() - started
    dives = dive_figures(results)
    first_case = dives[0]["case_stored"] if dives else None
    out: DemoFigures = {
        "demo_s": round(seconds, 1),
        "dives": dives,
        "learned": bool(first_case) and all(first_case in d["cases_retrieved"] for d in dives[1:]),
    }
    if quick:
        return out
    root = checkout_root(Path.cwd())
    if root is None:
        out["fresh"] = {"skipped": f"not run from a git checkout of {PROJECT}"}
        return out
    print("bench demo: cloning, installing and running the demo in a fresh folder", file=sys.stderr)
    with tempfile.TemporaryDirectory(prefix="aura-bench-fresh-") as tmp:
        try:
            out["fresh"] = fresh_setup(root, Path(tmp))
        except FreshRunError as exc:
            out["fresh"] = {"error": str(exc)}
    return out
