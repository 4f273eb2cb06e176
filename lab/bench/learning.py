"""`aura bench learning`: a season of dives, and what the operator's confirmations teach along it.

Faults drawn across the taxonomy and causes outside it (`OUTSIDE_TAXONOMY`) are met one after another, each at a
magnitude, side, thruster and pilot profile not met before for its cause. Every dive runs twice: with the
season's memory (every case the scripted operator confirmed so far, corrections included) and with an empty
memory. The season's run is distilled into the season's memory once the operator confirms it. Reported: CSS
(Agent A's) and operator turns by the encounter of a cause (1st, 2nd, 3rd, later) over the runs the detector
raised, the same with an empty memory, the runs never raised (apart), and the harm rate: the share of raised
dives diagnosed worse (lower CSS, or more turns) with the memory than without it. Where the points are lost
from the 2nd encounter on (`lost`): each run by what the season's memory held of its cause when it was met (no case,
its nearest case below `NEAR` alike, or one nearer), with the CSS points and the turns past the first it lost.

The season is drawn from the seed: the bench's is 1000, development uses any other (`--seed 7`).
"""

import contextlib
import math
import random
import statistics
import tempfile
from collections import defaultdict
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypedDict

import msgspec

from aura.common.schemas import Anomaly, SuspectedCause
from aura.common.taxonomy import Taxonomy, load_taxonomy
from aura.lab.bench.paper import Outcome, ScenarioSpec, run_scenario
from aura.lab.evaluation import css
from aura.lab.topside import MemoryFolder, Recorder, Topside

ENCOUNTERS = ("1", "2", "3", "later")
# A case less alike than this carries no weight of its own in the ranking (reasoning.Weights.case_ramp's start).
NEAR = 0.85
LOSSES = ("no_case", "far", "near")

# Each cause's variants: the fault's parameters as `aura sim --fault` takes them. A season draws an encounter's
# parameters and profile without replacement, so no encounter repeats a magnitude, side or profile of its cause.
THRUSTERS = ("1", "2", "3", "4", "5", "6")
VARIANTS: dict[str, Callable[[random.Random], str]] = {
    "thruster_failure": lambda r: f"thruster={r.choice(THRUSTERS)}",
    "thruster_degradation": lambda r: f"thruster={r.choice(THRUSTERS)},efficiency={r.choice((0.2, 0.3, 0.4, 0.5))}",
    "tether_snag": lambda r: (f"force={r.choice((25, 30, 40, 50, 60))},azimuth={r.choice((0, 90, 180, 270))}"
                              f",elevation={r.choice((0, 0, 20))}"),
    "payload_shift": lambda r: f"{r.choice(('roll', 'pitch'))}={r.choice((-25, -20, -15, 15, 20, 25))}",
    "magnetic_interference": lambda r: f"bias={r.choice((-45, -35, -25, 25, 35, 45))}",
    "buoyancy_loss": lambda r: f"mass={r.choice((0.4, 0.6, 0.8, 1.0, 1.5, 2.0))}",
    "depth_sensor_drift": lambda r: f"rate={r.choice((-0.15, -0.1, -0.08, 0.08, 0.1, 0.15))}",
    "entanglement_drag": lambda r: f"factor={r.choice((1.8, 2.2, 2.5, 3.0, 3.5))}",
    "water_current": lambda r: f"speed={r.choice((0.3, 0.4, 0.5))},direction={r.choice((0, 90, 180, 270))}",
    "ballast_lost": lambda r: f"mass={r.choice((0.5, 0.6, 0.7, 0.8, 0.9, 1.2))}",
    "thruster_reversed": lambda r: f"thruster={r.choice(THRUSTERS)}",
}
PROFILES = ("hover", "descend", "yaw", "transit", "mission")


@dataclass(frozen=True)
class Outside:
    """How the scripted operator knows a cause the taxonomy lacks."""

    truth: str
    description: str
    paper_class: str
    findings: tuple[tuple[str, str], ...] = ()


OUTSIDE: dict[str, Outside] = {
    "ballast_lost": Outside("ballast_weight_lost", "a trim weight came off the frame: the vehicle is lighter than "
                            "it was trimmed", "vertical_motion", (("vertical_idle_pwm", "holding_down"),)),
    "thruster_reversed": Outside("thruster_spinning_backwards", "a thruster spins the wrong way round (wiring or "
                                 "propeller reversed): it pushes against its command", "thruster_disturbance",
                                 (("motor_test", "one_reversed"),)),
}


def season(seed: int, per_cause: int, causes: Sequence[str] = tuple(VARIANTS)) -> list[ScenarioSpec]:
    """The season's dives in the order they are met: ``per_cause`` of each cause, each one's fault parameters
    and profile new for its cause, shuffled together."""
    rng = random.Random(seed)
    dives: list[list[ScenarioSpec]] = []
    for fault in causes:
        profiles = rng.sample(PROFILES, k=min(per_cause, len(PROFILES)))
        seen: set[str] = set()
        chosen: list[ScenarioSpec] = []
        for profile in profiles:
            params = VARIANTS[fault](rng)
            for _ in range(50):
                if params not in seen:
                    break
                params = VARIANTS[fault](rng)
            seen.add(params)
            outside = OUTSIDE.get(fault)
            spec = ScenarioSpec(fault=f"{fault}:{params}", profile=profile, seed=rng.randrange(1, 1_000_000))
            if outside is not None:
                spec = ScenarioSpec(fault=spec.fault, profile=profile, seed=spec.seed, truth=outside.truth,
                                    description=outside.description, findings=dict(outside.findings),
                                    paper_class=outside.paper_class)
            chosen.append(spec)
        dives.append(chosen)
    order = [i for i, chosen in enumerate(dives) for _ in chosen]
    rng.shuffle(order)
    out: list[ScenarioSpec] = []
    taken = [0] * len(dives)
    for i in order:
        out.append(dives[i][taken[i]])
        taken[i] += 1
    return out


class DiveRecord(TypedDict):
    """One dive of the season: with the season's memory, and (`_empty`) with an empty one."""

    fault: str
    profile: str
    truth: str
    encounter: int
    detected: bool
    css: int
    turns: int
    confirmed: str | None
    suspected: tuple[str, float] | None
    cases: list[tuple[str, float]]
    css_empty: int
    turns_empty: int
    suspected_empty: tuple[str, float] | None
    own_case: tuple[float, float] | None  # the nearest case of its cause in memory: similarity, same-cause probability


class EncounterFigures(TypedDict):
    css: float | None  # None: no detected run at this encounter
    turns: float | None
    css_empty: float | None
    turns_empty: float | None
    n: int


class LaterFigures(TypedDict):
    css: float | None
    turns: float | None
    n: int


class LostFigures(TypedDict):
    runs: int
    css_lost: int  # CSS points short of 5, summed
    extra_turns: int  # turns past the first, summed


class LearningSummary(TypedDict):
    by_encounter: dict[str, EncounterFigures]  # by ENCOUNTERS
    by_encounter_catalogued: dict[str, EncounterFigures]
    by_encounter_outside: dict[str, EncounterFigures]
    from_second: LaterFigures
    lost: dict[str, LostFigures]  # by LOSSES, over the detected runs from the 2nd encounter on
    harm_rate: float | None
    harmed: list[str]
    undetected: list[str]
    undiagnosed: list[str]
    dives: int
    runs: list[DiveRecord]


class LearningFigures(TypedDict):
    """What `aura bench learning` measures, and where it drew the curve (None without matplotlib)."""

    learning: LearningSummary
    plot: str | None


@dataclass
class Dive:
    spec: ScenarioSpec
    encounter: int  # 1: the first time this cause is met in the season
    with_memory: Outcome
    empty: Outcome
    own: tuple[float, float] | None = None  # the season memory's nearest case of its cause: similarity, probability

    @property
    def index(self) -> str:
        return ENCOUNTERS[min(self.encounter, len(ENCOUNTERS)) - 1]

    @property
    def harmed(self) -> bool:
        m, e = self.with_memory, self.empty
        return m.css_agent_a < e.css_agent_a or m.turns > e.turns

    def record(self) -> DiveRecord:
        m, e = self.with_memory, self.empty
        return {"fault": self.spec.fault, "profile": self.spec.profile, "truth": self.spec.true_cause(),
                "encounter": self.encounter, "detected": m.detected, "css": m.css_agent_a, "turns": m.turns,
                "confirmed": m.confirmed, "suspected": m.suspected, "cases": m.cases,
                "css_empty": e.css_agent_a, "turns_empty": e.turns, "suspected_empty": e.suspected,
                "own_case": self.own}

    @property
    def loss(self) -> str:
        """What memory held of this dive's cause when it was met (see `LOSSES`)."""
        return "no_case" if self.own is None else "far" if self.own[0] < NEAR else "near"


def _anomaly(recorder: Recorder) -> Anomaly | None:
    """The anomaly the detector raised in a run, as it went on the (in-process) bus."""
    for key, text in reversed(recorder.payloads):
        if key == "aura/anomaly":
            with contextlib.suppress(msgspec.ValidationError, msgspec.DecodeError):
                return msgspec.json.decode(text, type=Anomaly)
    return None


def nearest_own(anomaly: Anomaly | None, label: str,
                taught: Sequence[tuple[str, Anomaly]]) -> tuple[float, float] | None:
    """The nearest of the confirmed cases ``taught`` (label, stored anomaly) that has ``label``: its similarity to
    ``anomaly`` and the calibrated probability that the two share a cause; None without one."""
    from aura.reasoning.alike import probability
    from aura.reasoning.cases import blend, components

    best: tuple[float, float] | None = None
    for case_label, case in taught:
        if anomaly is None or case_label != label:
            continue
        where, shown = components(anomaly, case)
        found = (round(blend(where, shown), 3), round(probability(where, shown, label), 3))
        if math.isfinite(found[0]) and (best is None or found > best):
            best = found
    return best


def fly(specs: Sequence[ScenarioSpec], workdir: Path, progress: Callable[[], None] = lambda: None) -> list[Dive]:
    from aura.lab.calibrate.alike import stored

    taxonomy = load_taxonomy()
    met: dict[str, int] = defaultdict(int)
    dives: list[Dive] = []
    taught_cases: list[tuple[str, Anomaly]] = []  # what the season's memory holds, for `Dive.own`
    memory = MemoryFolder(workdir, "season").open()
    try:
        for n, spec in enumerate(specs):
            met[spec.true_cause()] += 1
            empty = MemoryFolder(workdir, f"empty-{n}").open()
            recorder = Recorder()
            try:
                alone = run_scenario(spec, "first", Topside(empty, taxonomy, recorder))
            finally:
                empty.close()
            progress()
            # the "priming" phase distils what the operator confirmed: the season's memory grows with every dive
            taught = run_scenario(spec, "priming", Topside(memory, taxonomy, Recorder()))
            progress()
            if alone.leaks or taught.leaks:
                raise RuntimeError(f"the injected fault leaked to the agents: {(alone.leaks + taught.leaks)[:5]}")
            for outcome in (alone, taught):
                outcome.css_agent_a = _css(outcome, spec, taxonomy)
            anomaly = _anomaly(recorder)
            dives.append(Dive(spec, met[spec.true_cause()], taught, alone,
                              nearest_own(anomaly, spec.true_cause(), taught_cases)))
            if anomaly is not None and taught.case_id is not None and taught.confirmed is not None:
                taught_cases.append((taught.confirmed, stored(anomaly)))
    finally:
        memory.close()
    return dives


def _css(outcome: Outcome, spec: ScenarioSpec, taxonomy: Taxonomy) -> int:
    """Agent A's CSS; for a cause outside the taxonomy, a check verifies it where what the pilot finds under it
    (the scenario's findings) is not what a healthy vehicle gives, as the rubric asks of a catalogued cause."""
    if not outcome.detected or spec.true_cause() in taxonomy.faults or not spec.findings:
        return outcome.css_agent_a
    checks = {k: msgspec.structs.replace(c, expect={**c.expect, spec.true_cause(): spec.findings[k]})
              if k in spec.findings else c for k, c in taxonomy.checks.items()}
    suspected = None if outcome.suspected is None else SuspectedCause(label=outcome.suspected[0],
                                                                       confidence=outcome.suspected[1])
    return css(suspected, outcome.check, spec.true_cause(), Taxonomy(taxonomy.faults, checks))


def _mean(values: Sequence[float]) -> float | None:
    return round(statistics.fmean(values), 3) if values else None


def curve(dives: Sequence[Dive], outside: frozenset[str] = frozenset()) -> dict[str, EncounterFigures]:
    """CSS and turns by encounter over the detected runs, with the memory and with an empty one."""
    out: dict[str, EncounterFigures] = {}
    for index in ENCOUNTERS:
        chosen = [d for d in dives if d.index == index and d.with_memory.detected
                  and (not outside or d.spec.true_cause() in outside)]
        out[index] = {"css": _mean([d.with_memory.css_agent_a for d in chosen]),
                      "turns": _mean([d.with_memory.turns for d in chosen]),
                      "css_empty": _mean([d.empty.css_agent_a for d in chosen]),
                      "turns_empty": _mean([d.empty.turns for d in chosen]), "n": len(chosen)}
    return out


def summary(dives: Sequence[Dive]) -> LearningSummary:
    taxonomy = load_taxonomy()
    detected = [d for d in dives if d.with_memory.detected and d.empty.detected]
    outside = frozenset(d.spec.true_cause() for d in dives if d.spec.true_cause() not in taxonomy.faults)
    catalogued = frozenset(d.spec.true_cause() for d in dives) - outside
    later = [d for d in detected if d.encounter >= 2]
    return {
        "by_encounter": curve(dives),
        "by_encounter_catalogued": curve(dives, catalogued),
        "by_encounter_outside": curve(dives, outside),
        "from_second": {"css": _mean([d.with_memory.css_agent_a for d in later]),
                        "turns": _mean([d.with_memory.turns for d in later]), "n": len(later)},
        "lost": {k: {"runs": sum(1 for d in later if d.loss == k and (d.with_memory.css_agent_a < 5
                                                                      or d.with_memory.turns > 1)),
                     "css_lost": sum(5 - d.with_memory.css_agent_a for d in later if d.loss == k),
                     "extra_turns": sum(d.with_memory.turns - 1 for d in later if d.loss == k)} for k in LOSSES},
        "harm_rate": round(sum(d.harmed for d in detected) / len(detected), 4) if detected else None,
        "harmed": [f"{d.spec.fault} ({d.spec.profile}), encounter {d.encounter}: CSS {d.empty.css_agent_a} -> "
                   f"{d.with_memory.css_agent_a}, turns {d.empty.turns} -> {d.with_memory.turns}"
                   for d in detected if d.harmed],
        "undetected": [f"{d.spec.fault} ({d.spec.profile})" for d in dives if not d.with_memory.detected],
        "undiagnosed": [f"{d.spec.fault} ({d.spec.profile})" for d in dives
                        if d.with_memory.detected and not d.with_memory.diagnosed],
        "dives": len(dives),
        "runs": [d.record() for d in dives],
    }


def plot(result: Mapping[str, Any], path: Path) -> str | None:
    """The curve as a picture beside the JSON; None when matplotlib is not installed."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    rows = result["by_encounter"]
    xs = [i for i, k in enumerate(ENCOUNTERS) if rows[k]["n"]]
    fig, (left, right) = plt.subplots(1, 2, figsize=(9, 3.5))
    for key, style, name in (("", "o-", "season's memory"), ("_empty", "s--", "empty memory")):
        left.plot(xs, [rows[ENCOUNTERS[i]][f"css{key}"] for i in xs], style, label=name)
        right.plot(xs, [rows[ENCOUNTERS[i]][f"turns{key}"] for i in xs], style, label=name)
    for ax, title in ((left, "CSS (detected runs)"), (right, "operator turns (detected runs)")):
        ax.set_xticks(range(len(ENCOUNTERS)), ["1st", "2nd", "3rd", "later"])
        ax.set_xlabel("encounter of the cause")
        ax.set_title(title)
        ax.grid(alpha=0.3)
    left.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return str(path)


def run(quick: bool, seed: int) -> LearningFigures:
    """The bench entry point: every cause met four times (quick: four causes, two of them outside, twice each)."""
    causes = ("thruster_failure", "water_current", "ballast_lost", "thruster_reversed") if quick else tuple(VARIANTS)
    specs = season(seed, 2 if quick else 4, causes)
    with tempfile.TemporaryDirectory(prefix="aura-bench-learning-") as tmp:
        dives = fly(specs, Path(tmp))
    learning = summary(dives)
    picture = plot(learning, Path(tempfile.gettempdir()) / f"aura-bench-learning-{seed}{'-quick' if quick else ''}.png")
    return {"learning": learning, "plot": picture}
