"""`aura bench paper`: the paper's evaluation protocol (Section V) and its Table I, measured.

Phase 1 primes an empty memory with operator-confirmed sessions; phase 2 runs new anomalies of the
same classes with other physical parameters, once with an empty memory (first encounter) and once
with the primed one (post-distillation). Each scenario runs the real parts in-process: the simulated
vehicle through the telemetry assembler and the twin, the detector with its shipped normative model,
memory on a real local Qdrant store, Agent A, Agent B's dialog, and the scripted operator, who alone
knows the injected fault.

Every payload the parts exchange and every LLM prompt is recorded; the bench fails if the injected
fault's specification or its parameters appear in any of them, or its label in what reaches the agents
from the vehicle (telemetry and anomaly), so the agents demonstrably work from telemetry and the
operator's answers only.
"""

import logging
import math
import statistics
import tempfile
import time
from collections import defaultdict
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from importlib.resources import files
from pathlib import Path
from typing import Any, Literal, NotRequired, TypedDict, cast

import msgspec

from aura.common.llm import LLMSettings, StructuredChat
from aura.common.schemas import (
    Anomaly,
    SuspectedCause,
)
from aura.common.taxonomy import PAPER_CLASSES, Taxonomy, load_taxonomy
from aura.common.tomlfile import parse_toml
from aura.lab.evaluation import MAX_TURNS, ScriptedOperator, css
from aura.lab.topside import MemoryFolder, Recorder, Topside
from aura.pipeline import COMMISSION_S, Scenario, commission, pairs
from aura.services.detector.detector import Detector
from aura.services.detector.model import default_model
from aura.sim.faults import parse_fault

log = logging.getLogger("aura.bench.paper")

# The paper's Table I: (CSS, turns) first encounter and post-distillation, per class and overall.
PAPER_TABLE: dict[str, tuple[float, float, float, float]] = {
    "thruster_disturbance": (2.6, 6.4, 4.6, 2.0),
    "vertical_motion": (2.9, 5.8, 4.9, 1.6),
    "rotational_motion": (2.5, 6.5, 4.8, 1.8),
    "overall": (2.7, 6.2, 4.8, 1.8),
}
CLASS_TITLES = {"thruster_disturbance": "Thruster Disturbance", "vertical_motion": "Vertical Motion Anomaly",
                "rotational_motion": "Rotational Motion Anomaly", "overall": "Overall Average"}

FAULT_AT = 30.0  # s of vehicle time before the fault: the vehicle is armed, submerged and settled
DETECT_WITHIN = 30.0  # s after onset; an anomaly not raised by then counts as missed


class ScenarioSpec(msgspec.Struct, kw_only=True, forbid_unknown_fields=True, rename={"paper_class": "class"}):
    fault: str
    profile: str = "transit"
    seed: int = 0
    truth: str | None = None  # the cause the operator finds; by default the fault's own label
    description: str | None = None  # the operator's words for a cause the taxonomy does not know
    # check id -> what the pilot finds, for a cause the catalogue cannot speak for (the catalogue's answers only)
    findings: dict[str, str] = {}
    paper_class: str | None = None

    @property
    def label(self) -> str:
        return self.fault.split(":", 1)[0]

    def true_cause(self) -> str:
        return self.truth or self.label

    def class_in(self, taxonomy: Taxonomy) -> str:
        if self.paper_class is None and self.label not in taxonomy.faults:
            raise ValueError(f"scenario {self.fault}: the taxonomy has no class for it; give one as class = ...")
        return self.paper_class or taxonomy.fault(self.label).paper_class

    def secrets(self) -> tuple[list[str], list[str]]:
        """What no payload may carry: the spec and its parameters; and what the vehicle side must not: the
        labels and the operator's words for the cause. Those two the operator says when it confirms, and
        from then on they are its own words in the dialog, the diagnosis and memory, as a label is."""
        _, _, rest = self.fault.partition(":")
        params = [p.strip() for p in rest.split(",") if p.strip()]
        anywhere = [self.fault, *params]
        vehicle_side = [self.label, self.true_cause(), *([self.description] if self.description else [])]
        return anywhere, vehicle_side


class Scenarios(msgspec.Struct, kw_only=True, forbid_unknown_fields=True):
    priming: list[ScenarioSpec]
    validation: list[ScenarioSpec]


def load_scenarios(path: Path | None = None) -> Scenarios:
    data = path.read_bytes() if path else (files("aura.lab.bench") / "data" / "paper-default.toml").read_bytes()
    where = str(path) if path else "paper-default.toml"
    scenarios = parse_toml(data.decode(), Scenarios, f"scenario file {where}")
    taxonomy = load_taxonomy()
    for spec in (*scenarios.priming, *scenarios.validation):
        parse_fault(spec.fault)  # a clear error for a fault `aura sim` would not take
        if spec.class_in(taxonomy) not in PAPER_CLASSES:
            raise ValueError(f"scenario {spec.fault}: class must be one of {', '.join(PAPER_CLASSES)}")
        for check, answer in spec.findings.items():
            if check not in taxonomy.checks or answer not in taxonomy.check(check).answers:
                raise ValueError(f"scenario {spec.fault}: finding {check} = {answer!r} is no catalogue check's answer")
    return scenarios


# --- recording what the parts exchange -------------------------------------------------------------


@dataclass(frozen=True)
class LLMChoice:
    """Which backend the agents use: `rules`, or `ollama` at a host with a model per agent."""

    backend: Literal["rules", "ollama"] = "rules"
    host: str | None = None
    agent_a_model: str = "gemma3:4b"
    agent_b_model: str = "gemma3:27b"
    timeout_s: float = 60.0

    def chat(self, model: str) -> Any:
        if self.backend == "rules":
            return None
        return StructuredChat(LLMSettings(backend="ollama", model=model, timeout_s=self.timeout_s), host=self.host)


# --- one scenario ----------------------------------------------------------------------------------


# One run as the report shows it ("class" is a keyword: the functional form).
RunRecord = TypedDict("RunRecord", {
    "phase": str, "fault": str, "profile": str, "class": str, "truth": str, "detected": bool,
    "css_agent_a": int, "css_agent_b": int, "turns": int, "confirmed": str | None,
    "suspected": tuple[str, float] | None, "check": str | None, "cases": list[tuple[str, float]],
    "agent_b_lead": tuple[str, float] | None})


@dataclass
class Outcome:
    spec: ScenarioSpec
    phase: Literal["priming", "first", "post"]
    detected: bool = False
    css_agent_a: int = 1
    css_agent_b: int = 1
    turns: int = MAX_TURNS
    confirmed: str | None = None
    backends: list[str] = field(default_factory=list)
    leaks: list[str] = field(default_factory=list)
    case_id: str | None = None
    seconds: float = 0.0
    suspected: tuple[str, float] | None = None  # Agent A's named cause and its confidence
    check: str | None = None  # Agent A's proposed check
    cases: list[tuple[str, float]] = field(default_factory=list)  # what memory returned: label, similarity
    agent_b_lead: tuple[str, float] | None = None  # Agent B's first leading hypothesis

    @property
    def diagnosed(self) -> bool:
        return self.confirmed == self.spec.true_cause()

    def record(self, taxonomy: Taxonomy) -> RunRecord:
        """The run as the report shows it: what the agents made of it, beside what was injected."""
        return {"phase": self.phase, "fault": self.spec.fault, "profile": self.spec.profile,
                "class": self.spec.class_in(taxonomy), "truth": self.spec.true_cause(), "detected": self.detected,
                "css_agent_a": self.css_agent_a, "css_agent_b": self.css_agent_b, "turns": self.turns,
                "confirmed": self.confirmed, "suspected": self.suspected, "check": self.check,
                "cases": self.cases, "agent_b_lead": self.agent_b_lead}


@dataclass(frozen=True)
class Vehicle:
    """A commissioned run's one vehicle: every scenario flies it, against a twin fitted to it."""

    seed: int
    twin_params: str  # the fitted parameter file


# The commissioned run's vehicle: a seed clear of calibration's and the detector bench's.
COMMISSIONED_VEHICLE = 2_000_000


def detect(spec: ScenarioSpec, recorder: Recorder, frame: str = "vectored",
           vehicle: Vehicle | None = None) -> Anomaly | None:
    """Fly the scenario until the detector raises its first anomaly (or give up)."""
    scenario = Scenario(pilot=spec.profile, faults=(spec.fault,), fault_at=FAULT_AT, seed=spec.seed,
                        duration=FAULT_AT + DETECT_WITHIN)
    if vehicle is not None:
        scenario = scenario.on_commissioned(vehicle.seed, vehicle.twin_params)
    detector = Detector(default_model(frame, commissioned=vehicle is not None))
    for real, twin in pairs(scenario):
        recorder.put("aura/telemetry/real", real)
        recorder.put("aura/telemetry/twin", twin)
        result = detector.step(real, twin)
        if result.anomaly is not None and result.anomaly.onset_t >= FAULT_AT - 1.0:
            recorder.put("aura/anomaly", result.anomaly)
            return result.anomaly
    return None


def run_scenario(spec: ScenarioSpec, phase: Literal["priming", "first", "post"], parts: Topside,
                 vehicle: Vehicle | None = None) -> Outcome:
    started = time.perf_counter()
    outcome = Outcome(spec, phase)
    anomaly = detect(spec, parts.recorder, vehicle=vehicle)
    if anomaly is not None:
        outcome.detected = True
        characterisation = parts.characterise(anomaly)
        truth = spec.true_cause()
        outcome.css_agent_a = css(characterisation.suspected, characterisation.check, truth, parts.taxonomy)
        suspected = characterisation.suspected
        outcome.suspected = (suspected.label, round(suspected.confidence, 3)) if suspected else None
        outcome.check = characterisation.check
        outcome.cases = [(c.label, round(c.score, 3)) for c in characterisation.retrieved]
        outcome.backends.append(characterisation.backend)
        operator = ScriptedOperator(truth, parts.taxonomy, description=spec.description or "", findings=spec.findings)
        first, diagnosis, backends = parts.dialog(characterisation, operator)
        outcome.backends += backends
        if first is not None and first.hypotheses:
            lead = first.hypotheses[0]
            outcome.agent_b_lead = (lead.label, round(lead.probability, 3))
            outcome.css_agent_b = css(SuspectedCause(label=lead.label, confidence=lead.probability),
                                      first.check or lead.test, truth, parts.taxonomy)
        if diagnosis is not None and diagnosis.root_cause is not None:
            outcome.confirmed = diagnosis.root_cause.label
            outcome.turns = operator.turns
            if phase == "priming":
                outcome.case_id = parts.distil(diagnosis).case_id
    outcome.leaks = parts.recorder.leaks(spec.secrets())
    outcome.seconds = time.perf_counter() - started
    return outcome


def run_protocol(scenarios: Scenarios, workdir: Path, llm: LLMChoice = LLMChoice(),
                 progress: Callable[[], None] | None = None, vehicle: Vehicle | None = None) -> list[Outcome]:
    taxonomy = load_taxonomy()
    outcomes: list[Outcome] = []
    agent_a_chat, agent_b_chat = llm.chat(llm.agent_a_model), llm.chat(llm.agent_b_model)

    def step(spec: ScenarioSpec, phase: Literal["priming", "first", "post"], memory: Any) -> Outcome:
        outcome = run_scenario(spec, phase, Topside(memory, taxonomy, Recorder(), agent_a_chat, agent_b_chat), vehicle)
        if progress is not None:
            progress()
        return outcome

    primed = MemoryFolder(workdir, "primed").open()
    try:
        outcomes += [step(spec, "priming", primed) for spec in scenarios.priming]
        for spec in scenarios.validation:
            empty = MemoryFolder(workdir, f"empty-{len(outcomes)}").open()
            try:
                outcomes.append(step(spec, "first", empty))
            finally:
                empty.close()
            outcomes.append(step(spec, "post", primed))
    finally:
        primed.close()
    return outcomes


# --- the table -------------------------------------------------------------------------------------


def mean_sd(values: Sequence[float]) -> tuple[float, float]:
    if not values:
        return math.nan, math.nan
    return statistics.fmean(values), statistics.stdev(values) if len(values) > 1 else 0.0


class ClassRow(TypedDict):
    """One row of Table I: means (and SDs) over the runs the detector raised, `_all_runs` over every run."""

    css_first: float
    css_first_sd: float
    css_agent_b_first: float
    turns_first: float
    turns_first_sd: float
    diagnosed_first: int
    n_first: int
    css_first_all_runs: float
    turns_first_all_runs: float
    undetected_first: int
    css_post: float
    css_post_sd: float
    css_agent_b_post: float
    turns_post: float
    turns_post_sd: float
    diagnosed_post: int
    n_post: int
    css_post_all_runs: float
    turns_post_all_runs: float
    undetected_post: int


def table(outcomes: Sequence[Outcome], taxonomy: Taxonomy) -> dict[str, ClassRow]:
    groups: dict[str, dict[str, list[Outcome]]] = defaultdict(lambda: defaultdict(list))
    for outcome in outcomes:
        if outcome.phase == "priming":
            continue
        cls = outcome.spec.class_in(taxonomy)
        groups[cls][outcome.phase].append(outcome)
        groups["overall"][outcome.phase].append(outcome)
    rows: dict[str, ClassRow] = {}
    for cls in (*PAPER_CLASSES, "overall"):
        if cls not in groups:
            continue
        row: dict[str, Any] = {}
        for phase in ("first", "post"):
            everyone = groups[cls][phase]
            # A run the detector never raised says nothing of the agents: the means are over the raised runs
            # (`undetected` lists the others; the detector's bench counts them). `_all_runs`: a miss as 1 and 10 turns.
            chosen = [o for o in everyone if o.detected]
            css_a, css_a_sd = mean_sd([o.css_agent_a for o in chosen])
            css_b, _ = mean_sd([o.css_agent_b for o in chosen])
            turns, turns_sd = mean_sd([o.turns for o in chosen])
            row |= {f"css_{phase}": round(css_a, 2), f"css_{phase}_sd": round(css_a_sd, 2),
                    f"css_agent_b_{phase}": round(css_b, 2),
                    f"turns_{phase}": round(turns, 2), f"turns_{phase}_sd": round(turns_sd, 2),
                    f"diagnosed_{phase}": sum(o.diagnosed for o in chosen), f"n_{phase}": len(chosen),
                    f"css_{phase}_all_runs": round(mean_sd([o.css_agent_a for o in everyone])[0], 2),
                    f"turns_{phase}_all_runs": round(mean_sd([o.turns for o in everyone])[0], 2),
                    f"undetected_{phase}": len(everyone) - len(chosen)}
        rows[cls] = cast(ClassRow, row)  # its keys are made per phase above
    return rows


def backend_shares(outcomes: Sequence[Outcome]) -> dict[str, float]:
    """The share of the agents' answers each backend produced: `rules` (fallbacks included) or `ollama`."""
    counts: dict[str, int] = defaultdict(int)
    for outcome in outcomes:
        for backend in outcome.backends:
            counts[backend.split(" (", 1)[0]] += 1
    total = sum(counts.values()) or 1
    return {name: round(count / total, 3) for name, count in sorted(counts.items())}


def unprimed(outcomes: Sequence[Outcome]) -> str | None:
    """What to tell the user when priming sessions left no case in memory (the protocol primes with every one)."""
    priming = [o for o in outcomes if o.phase == "priming"]
    missing = [o for o in priming if o.case_id is None]
    if not missing:
        return None
    why = "; ".join(f"{o.spec.fault} ({o.spec.profile}): " + ("not raised by the detector" if not o.detected else
                                                           "not confirmed in the dialog") for o in missing)
    return (f"{len(missing)} of {len(priming)} priming sessions left no case in memory, so post-distillation is "
            f"measured with {len(priming) - len(missing)}: {why}")


def print_table(rows: dict[str, ClassRow]) -> None:
    from rich.console import Console
    from rich.table import Table

    out = Table(title="Table I: performance improvement via human-in-the-loop distillation (this run | paper)")
    for column in ("use case", "CSS first", "turns first", "CSS post", "turns post", "Agent B CSS first/post"):
        out.add_column(column)
    for cls, row in rows.items():
        paper = PAPER_TABLE[cls]
        out.add_row(
            CLASS_TITLES[cls],
            f"{row['css_first']:.1f} (±{row['css_first_sd']:.1f}) | {paper[0]}",
            f"{row['turns_first']:.1f} (±{row['turns_first_sd']:.1f}) | {paper[1]}",
            f"{row['css_post']:.1f} (±{row['css_post_sd']:.1f}) | {paper[2]}",
            f"{row['turns_post']:.1f} (±{row['turns_post_sd']:.1f}) | {paper[3]}",
            f"{row['css_agent_b_first']:.1f} / {row['css_agent_b_post']:.1f}",
        )
    Console(stderr=True).print(out)


class PrimingRun(TypedDict):
    fault: str
    confirmed: str | None
    turns: int
    case: str | None


class UndetectedRun(TypedDict):
    phase: str
    fault: str
    profile: str
    truth: str


class CommissionedVehicle(TypedDict):
    seed: int
    fitted: dict[str, float]


class PaperFigures(TypedDict):
    """What `aura bench paper` measures: Table I (`classes`), the overall row's means on top (None: no run)."""

    css_first: float | None
    css_post: float | None
    turns_first: float | None
    turns_post: float | None
    classes: dict[str, ClassRow]
    priming: list[PrimingRun]
    unprimed: str | None
    missed_detections: list[str]
    undetected: list[UndetectedRun]
    undiagnosed: list[str]
    runs: list[RunRecord]
    llm: str
    backend_share: dict[str, float]
    llm_table: bool
    truth_leaks: list[str]
    seconds: float
    vehicle: NotRequired[CommissionedVehicle]  # with --commissioned


def evaluate(scenarios: Scenarios, *, llm: LLMChoice = LLMChoice(), show_progress: bool = True,
             vehicle: Vehicle | None = None) -> PaperFigures:
    taxonomy = load_taxonomy()
    total = len(scenarios.priming) + 2 * len(scenarios.validation)
    with tempfile.TemporaryDirectory(prefix="aura-bench-paper-") as tmp, _Progress(total, show_progress) as advance:
        started = time.perf_counter()
        outcomes = run_protocol(scenarios, Path(tmp), llm, advance, vehicle)
        seconds = time.perf_counter() - started
    rows = table(outcomes, taxonomy)
    warning = unprimed(outcomes)
    leaks = sorted({leak for o in outcomes for leak in o.leaks})
    shares = backend_shares(outcomes)
    overall = rows.get("overall")
    result: PaperFigures = {
        "css_first": overall["css_first"] if overall else None, "css_post": overall["css_post"] if overall else None,
        "turns_first": overall["turns_first"] if overall else None,
        "turns_post": overall["turns_post"] if overall else None,
        "classes": rows,
        "priming": [{"fault": o.spec.fault, "confirmed": o.confirmed, "turns": o.turns, "case": o.case_id}
                    for o in outcomes if o.phase == "priming"],
        "unprimed": warning,
        "missed_detections": [f"{o.phase}: {o.spec.fault}" for o in outcomes if not o.detected],
        "undetected": [{"phase": o.phase, "fault": o.spec.fault, "profile": o.spec.profile,
                        "truth": o.spec.true_cause()} for o in outcomes if not o.detected and o.phase != "priming"],
        "undiagnosed": [f"{o.phase}: {o.spec.fault}" for o in outcomes if o.detected and not o.diagnosed],
        "runs": [o.record(taxonomy) for o in outcomes],
        "llm": llm.backend,
        "backend_share": shares,
        # A table is the LLM's only if every answer came from it.
        "llm_table": llm.backend == "ollama" and set(shares) == {"ollama"},
        "truth_leaks": leaks,
        "seconds": round(seconds, 1),
    }
    if show_progress and rows:
        print_table(rows)
    if warning is not None:
        log.warning("%s", warning)
    if leaks:
        raise RuntimeError(f"the injected fault leaked to the agents: {leaks[:5]}")
    return result


class _Progress:
    """A rich progress bar on stderr (or nothing), advanced once per scenario run."""

    def __init__(self, total: int, show: bool) -> None:
        self.total, self.show = total, show

    def __enter__(self) -> Any:
        if not self.show:
            return lambda: None
        from rich.console import Console
        from rich.progress import Progress

        self._bar = Progress(console=Console(stderr=True), transient=True)
        self._bar.start()
        task = self._bar.add_task("paper protocol", total=self.total)
        return lambda: self._bar.advance(task)

    def __exit__(self, *_: object) -> None:
        if self.show:
            self._bar.stop()


def quick_scenarios(scenarios: Scenarios) -> Scenarios:
    """One validation scenario per class, for a smoke run."""
    taxonomy = load_taxonomy()
    seen: dict[str, ScenarioSpec] = {}
    for spec in scenarios.validation:
        seen.setdefault(spec.class_in(taxonomy), spec)
    return Scenarios(priming=scenarios.priming, validation=list(seen.values()))


def run(quick: bool, seed: int, scenarios_file: Path | None = None, llm: LLMChoice = LLMChoice(), *,
        commissioned: bool = False) -> PaperFigures:
    """The bench entry point: the default scenarios (or a file), the full protocol (or one per class);
    `commissioned`: every scenario on one vehicle whose twin was fitted to its nominal running first."""
    del seed  # the scenarios carry their own seeds, so that anyone reproduces the same runs
    scenarios = quick_scenarios(load_scenarios(scenarios_file)) if quick else load_scenarios(scenarios_file)
    if not commissioned:
        return evaluate(scenarios, llm=llm)
    with tempfile.TemporaryDirectory(prefix="aura-commission-") as folder:
        report, fitted = commission(COMMISSIONED_VEHICLE, COMMISSIONED_VEHICLE + 10, folder,
                                    30.0 if quick else COMMISSION_S)
        result = evaluate(scenarios, llm=llm, vehicle=Vehicle(COMMISSIONED_VEHICLE, fitted))
    result["vehicle"] = {"seed": COMMISSIONED_VEHICLE, "fitted": {k: round(v, 3) for k, v in report.knobs.items()}}
    return result


