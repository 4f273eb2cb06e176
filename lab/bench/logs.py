"""`aura bench logs DIR`: labelled recordings of a real autopilot through the whole pipeline, measured.

A folder of `.tlog` files, each with a sidecar that gives its label and, for a fault, its onset:

- the development set's `RUN.meta.json` (`label`, `frame`, and `event_times_rel_s.t0`: the onset in
  seconds from the log's first record), or
- a hand-written `RUN.toml`:

      label = "thruster_failure"   # a taxonomy label, or "nominal"
      onset_s = 66.4               # seconds from the log's first record (faults only)
      frame = "vectored"           # optional: vectored or vectored_6dof (else the log's own)

Nominal recordings serve for commissioning (`aura commission`) and for counting false alarms; where the
same recordings serve both, each nominal one is measured on a vehicle commissioned without it
(leave-one-out), and each fault on one commissioned on all of them. Out of the box (`shipped`), the twin and
detector are the ones AURA ships for the frame. Each run replays the log through the telemetry Assembler and
the twin (`pipeline.replay`), the detector, then Agent A and Agent B's dialog with the scripted operator of
`aura bench paper`, who knows the label and nothing else; the agents see only the log's telemetry.

The log's clock: vehicle time is ATTITUDE.time_boot_ms; the sidecar's onset is on the log's own record
stamps. Their offset (median over the log's ATTITUDE messages) maps one onto the other.
"""

import json
import math
import statistics
import tempfile
import time
import tomllib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NotRequired, TypedDict, cast

from aura.common.schemas import Anomaly, DialogTurn

NOMINAL = "nominal"
# An anomaly whose onset is this long before the labelled onset is still the fault's (the label's onset is the
# moment the fault was commanded; the detector's onset is an estimate from the first exceeding samples).
ONSET_SLACK_S = 1.0
# A fault not detected this long after its onset counts as missed.
DETECT_WITHIN_S = 30.0


class RecordingError(ValueError):
    """A recording whose sidecar is missing or malformed."""


@dataclass(frozen=True)
class Recording:
    path: Path
    label: str
    onset_s: float | None  # from the log's first record; None for a nominal recording
    frame: str | None = None

    @property
    def name(self) -> str:
        return self.path.stem

    @property
    def nominal(self) -> bool:
        return self.label == NOMINAL


def read_sidecar(tlog: Path) -> Recording:
    """The recording's label and onset from `RUN.meta.json` or `RUN.toml` beside `RUN.tlog`."""
    meta, hand = tlog.with_suffix(".meta.json"), tlog.with_suffix(".toml")
    try:
        if meta.is_file():
            data = json.loads(meta.read_text(encoding="utf-8"))
            onset = (data.get("event_times_rel_s") or {}).get("t0")
        elif hand.is_file():
            data = tomllib.loads(hand.read_text(encoding="utf-8"))
            onset = data.get("onset_s")
        else:
            raise RecordingError(f"{tlog.name}: no sidecar ({meta.name} or {hand.name})")
    except (OSError, json.JSONDecodeError, tomllib.TOMLDecodeError) as exc:
        raise RecordingError(f"{tlog.name}: unreadable sidecar: {exc}") from None
    label = data.get("label")
    if not isinstance(label, str) or not label:
        raise RecordingError(f"{tlog.name}: the sidecar gives no label")
    frame = data.get("frame")
    if label == NOMINAL:
        return Recording(tlog, label, None, frame if isinstance(frame, str) else None)
    if not isinstance(onset, int | float) or not math.isfinite(onset) or onset < 0:
        raise RecordingError(f"{tlog.name}: a fault ({label}) needs its onset in seconds from the log's start")
    return Recording(tlog, label, float(onset), frame if isinstance(frame, str) else None)


def discover(folder: Path) -> list[Recording]:
    """Every `.tlog` in the folder with its sidecar, by name."""
    if not folder.is_dir():
        raise RecordingError(f"no such folder: {folder}")
    found = [read_sidecar(p) for p in sorted(folder.glob("*.tlog"))]
    if not found:
        raise RecordingError(f"{folder}: no .tlog recordings")
    return found


# --- one replay through the detector ---------------------------------------------------------------


@dataclass(frozen=True)
class Setup:
    """What a run flies on: the twin's parameters and settings, the detector's model and settings."""

    name: str
    params: str
    model: Any  # NormativeModel
    twin: dict[str, Any] = field(default_factory=dict)
    detector: dict[str, Any] = field(default_factory=dict)
    profile: Any = None  # the VehicleProfile a commissioned setup came from


# What deploy/aura.toml has a vehicle not commissioned take from its own attitude instead of testing it.
UNCOMMISSIONED_ATTITUDE = ("roll", "pitch", "roll_rate", "pitch_rate")


def shipped(frame: str, drive: str = "servo") -> Setup:
    """The twin and detector AURA ships for the frame: what a real vehicle gets out of the box (deploy/aura.toml:
    the twin driven by its SERVO_OUTPUT_RAW on the vehicle's own attitude, which is not tested; no draw cues),
    or with `drive` pilot what the simulator's get."""
    from aura.calibrate import _params_for
    from aura.services.detector.model import default_model, default_model_path

    if drive == "servo" and default_model_path(frame, twin_mode="servo").is_file():
        return Setup("shipped", _params_for(frame), default_model(frame, twin_mode="servo"),
                     twin={"input": "servo", "follow": list(UNCOMMISSIONED_ATTITUDE)},
                     detector={"draw": False, "leave_out": list(UNCOMMISSIONED_ATTITUDE)})
    return Setup("shipped_pilot", _params_for(frame), default_model(frame))


@dataclass
class Flight:
    """One recording replayed: its anomalies, how long it ran armed, its clock, and the wall time it took."""

    anomalies: list[Anomaly]
    armed_s: float
    offset_s: float  # vehicle time less the log's record time (s since its first record)
    samples: int
    log_s: float
    wall_s: float
    frame: str | None

    def vehicle_t(self, rel_s: float) -> float:
        return rel_s + self.offset_s


class _Clock:
    """The log's record stamps against ATTITUDE.time_boot_ms, as the messages go by."""

    def __init__(self) -> None:
        self.first: float | None = None
        self.offsets: list[float] = []

    def __call__(self, msg: Any) -> None:
        stamp = float(getattr(msg, "_timestamp", 0.0))
        if self.first is None:
            self.first = stamp
        if msg.get_type() == "ATTITUDE":
            self.offsets.append(msg.time_boot_ms / 1000.0 - (stamp - self.first))

    @property
    def offset(self) -> float:
        return statistics.median(self.offsets) if self.offsets else 0.0


def fly(recording: Recording, setup: Setup) -> Flight:
    """Replay the recording through the twin and the detector; every anomaly it raises."""
    import msgspec

    from aura.pipeline import replay
    from aura.services.detector.config import DetectorSettings
    from aura.services.detector.detector import Detector

    settings = msgspec.convert({"frame": setup.model.frame, **setup.detector}, DetectorSettings)
    detector = Detector(setup.model, settings)
    clock = _Clock()
    anomalies: list[Anomaly] = []
    armed_s, last_t, first_t, samples, frame = 0.0, None, None, 0, None
    started = time.perf_counter()
    for real, twin in replay(str(recording.path), params=setup.params, twin=setup.twin, on_message=clock):
        samples += 1
        frame = real.frame or frame
        if first_t is None:
            first_t = real.t
        if last_t is not None and real.armed and 0.0 < real.t - last_t < 1.0:
            armed_s += real.t - last_t
        last_t = real.t
        result = detector.step(real, twin)
        if result.anomaly is not None:
            anomalies.append(result.anomaly)
    wall = time.perf_counter() - started
    log_s = (last_t - first_t) if last_t is not None and first_t is not None else 0.0
    return Flight(anomalies, armed_s, clock.offset, samples, log_s, wall, frame)


# --- the agents on an anomaly ----------------------------------------------------------------------


@dataclass
class Leads:
    """The leading hypothesis of each agent turn the operator saw, and the surest wrong one."""

    turns: list[tuple[str, float]] = field(default_factory=list)
    max_wrong: float = 0.0


def _recording_operator(truth: str, taxonomy: Any, leads: Leads) -> Any:
    from aura.lab.evaluation import ScriptedOperator

    class Recorded(ScriptedOperator):
        def respond(self, agent_turn: DialogTurn, t: float = 0.0) -> DialogTurn | None:
            if agent_turn.who == "agent" and agent_turn.hypotheses:
                lead = agent_turn.hypotheses[0]
                leads.turns.append((lead.label, round(lead.probability, 3)))
                wrong = [h.probability for h in agent_turn.hypotheses if h.label != self.truth]
                leads.max_wrong = max([leads.max_wrong, *wrong])
            return super().respond(agent_turn, t)

    return Recorded(truth, taxonomy)


Lead = tuple[str, float]  # a cause and its confidence or probability


class Diagnosed(TypedDict):
    agent_a: Lead | None
    agent_b_first: Lead | None
    agent_b_after_check: Lead | None
    agent_b_leads: list[Lead]
    max_wrong_probability: float
    confirmed: str | None
    turns: int | None  # None unless the dialog confirmed the truth


class CaughtAnomaly(TypedDict):
    test: str
    mode: str | None
    md2: float
    threshold: float
    channels: list[Lead]


class RunFigures(TypedDict):
    """One recording's figures; a fault's detection (and, with the agents, their `Diagnosed` figures) after
    its onset; a recording that could not be commissioned has only the first keys and a `note`."""

    run: str
    label: str
    setup: str | None
    frame: NotRequired[str]
    log_s: float
    nominal_s: float
    replay_x: float | None
    false_alarms: int
    false_alarm_at_s: NotRequired[list[float]]
    false_alarm_channels: NotRequired[list[list[Lead]]]
    detected: NotRequired[bool | None]
    delay_s: NotRequired[float | None]
    anomaly: NotRequired[CaughtAnomaly | None]
    agent_a: NotRequired[Lead | None]
    agent_b_first: NotRequired[Lead | None]
    agent_b_after_check: NotRequired[Lead | None]
    agent_b_leads: NotRequired[list[Lead]]
    max_wrong_probability: NotRequired[float]
    confirmed: NotRequired[str | None]
    turns: NotRequired[int | None]
    note: NotRequired[str]


def diagnose(anomaly: Anomaly, truth: str, parts: Any) -> Diagnosed:
    """Agent A's characterisation and Agent B's dialog with the scripted operator, as the report shows them."""
    characterisation = parts.characterise(anomaly)
    suspected = characterisation.suspected
    leads = Leads()
    operator = _recording_operator(truth, parts.taxonomy, leads)
    first, diagnosis, _ = parts.dialog(characterisation, operator)
    if first is not None and first.hypotheses and not leads.turns:
        leads.turns.append((first.hypotheses[0].label, round(first.hypotheses[0].probability, 3)))
    confirmed = diagnosis.root_cause.label if diagnosis is not None and diagnosis.root_cause is not None else None
    return {
        "agent_a": (suspected.label, round(suspected.confidence, 3)) if suspected else None,
        "agent_b_first": leads.turns[0] if leads.turns else None,
        # After the operator's first answer; a dialog confirmed at once keeps its first lead.
        "agent_b_after_check": leads.turns[min(1, len(leads.turns) - 1)] if leads.turns else None,
        "agent_b_leads": leads.turns,
        "max_wrong_probability": round(leads.max_wrong, 3),
        "confirmed": confirmed,
        "turns": operator.turns if confirmed == truth else None,
    }


# --- the bench -------------------------------------------------------------------------------------


def _top(anomaly: Anomaly, k: int = 3) -> list[tuple[str, float]]:
    return [(c, round(v, 2)) for c, v in sorted(anomaly.contributions.items(), key=lambda kv: -kv[1])[:k]]


def measure_run(recording: Recording, setup: Setup, parts: Any, *, agents: bool = True) -> RunFigures:
    """One recording: its false alarms (nominal running before any onset), and for a fault its detection,
    delay and what the agents made of it."""
    flight = fly(recording, setup)
    onset = flight.vehicle_t(recording.onset_s) if recording.onset_s is not None else None
    false_alarms = [a for a in flight.anomalies if onset is None or a.onset_t < onset - ONSET_SLACK_S]
    nominal_s = flight.armed_s
    if onset is not None:
        # Only the running before the fault counts as nominal.
        end = flight.vehicle_t(0.0) + flight.log_s
        nominal_s = max(0.0, flight.armed_s - max(0.0, end - onset))
    out: RunFigures = {
        "run": recording.name, "label": recording.label, "setup": setup.name, "frame": setup.model.frame,
        "log_s": round(flight.log_s, 1), "nominal_s": round(nominal_s, 1),
        "replay_x": round(flight.log_s / flight.wall_s, 1) if flight.wall_s > 0 else None,
        "false_alarms": len(false_alarms),
        "false_alarm_at_s": [round(a.onset_t - flight.offset_s, 1) for a in false_alarms],
        "false_alarm_channels": [_top(a) for a in false_alarms],
    }
    if onset is None:
        return out
    caught = first_caught(flight, onset)
    out |= {"detected": caught is not None, "delay_s": None, "anomaly": None}
    if caught is None:
        return out
    out["delay_s"] = round(caught.detected_t - onset, 2)
    anomaly: CaughtAnomaly = {"test": caught.test, "mode": caught.mode, "md2": round(caught.md2, 1),
                              "threshold": round(caught.threshold, 1), "channels": _top(caught)}
    out["anomaly"] = anomaly
    if agents:
        d = diagnose(caught, recording.label, parts)
        # key by key: mypy takes no other TypedDict as a part of this one
        out |= {"agent_a": d["agent_a"], "agent_b_first": d["agent_b_first"],
                "agent_b_after_check": d["agent_b_after_check"], "agent_b_leads": d["agent_b_leads"],
                "max_wrong_probability": d["max_wrong_probability"], "confirmed": d["confirmed"], "turns": d["turns"]}
    return out


Commissioner = Callable[[Sequence[Recording], str], Setup]


def first_caught(flight: Flight, onset: float) -> Anomaly | None:
    """The flight's first anomaly of the fault that started at ``onset`` (vehicle time), if raised in time."""
    return next((a for a in flight.anomalies if onset - ONSET_SLACK_S <= a.onset_t
                 and a.detected_t <= onset + DETECT_WITHIN_S), None)


def caught_anomalies(folder: Path, commissioner: Commissioner | None = None) -> list[tuple[str, Anomaly]]:
    """(label, the anomaly raised) for each fault recording in the folder the shipped setup detects and, with a
    commissioner, each one a vehicle commissioned on the folder's nominal recordings of its frame detects: what a real
    autopilot gives the rules to read, for `aura calibrate-cues --recordings`."""
    recordings = discover(folder)
    frames = {r.name: _frame(r) for r in recordings}
    commissioned: dict[str, Setup] = {}
    out = []
    for recording in recordings:
        if recording.onset_s is None:
            continue
        frame = frames[recording.name]
        setups = [shipped(frame)]
        pool = [r for r in recordings if r.nominal and frames[r.name] == frame]
        if commissioner is not None and pool:
            if frame not in commissioned:
                commissioned[frame] = commissioner(pool, "+".join(r.name for r in pool))
            setups.append(commissioned[frame])
        for setup in setups:
            flight = fly(recording, setup)
            caught = first_caught(flight, flight.vehicle_t(recording.onset_s))
            if caught is not None:
                out.append((recording.label, caught))
    return out


def poisson_upper(count: int, level: float = 0.95) -> float:
    """The one-sided upper confidence bound on a Poisson mean after `count` events."""
    from scipy.stats import chi2

    return float(chi2.ppf(level, 2 * (count + 1)) / 2.0)


class LogsSummary(TypedDict):
    false_alarms: int
    nominal_hours: float
    false_alarms_per_hour: float | None  # None: no nominal running
    false_alarms_per_hour_95_upper: float | None
    nominal_runs_with_false_alarm: list[str]
    faults: int
    detected_share: float | None  # None: no fault recording
    median_delay_s: float | None
    max_delay_s: float | None
    top1_share: float | None
    top1_share_agent_a: float | None
    top1_share_after_check: float | None
    wrong_held_at_0_9: list[str]
    turns_mean: float | None
    real_time_factor: float | None


class SetupFigures(LogsSummary):
    runs: list[RunFigures]


class LogsFigures(SetupFigures):
    """What `aura bench logs` measures: out of the box and (unless --shipped) commissioned; the last of the
    two also at the top, named by `setup`."""

    folder: str
    shipped: SetupFigures
    commissioned: NotRequired[SetupFigures]
    setup: str


def summarise(runs: Sequence[Mapping[str, Any]]) -> LogsSummary:
    """The figures over runs: false alarms per hour of nominal running (with the 95% upper bound), the share
    detected, their median and worst delay, top-1 shares, turns, and the replay's real-time factor."""
    hours = sum(r["nominal_s"] for r in runs) / 3600.0
    count = sum(r["false_alarms"] for r in runs)
    faults = [r for r in runs if r["label"] != NOMINAL]
    caught = [r for r in faults if r.get("detected")]
    delays = [r["delay_s"] for r in caught]
    def share(key: str) -> float | None:
        if not faults:
            return None
        return round(sum(1 for r in caught if (r.get(key) or ("",))[0] == r["label"]) / len(faults), 3)
    log_s = sum(r["log_s"] for r in runs)
    wall_s = sum(r["log_s"] / r["replay_x"] for r in runs if r.get("replay_x"))
    return {
        "false_alarms": count, "nominal_hours": round(hours, 3),
        "false_alarms_per_hour": round(count / hours, 2) if hours > 0 else None,
        "false_alarms_per_hour_95_upper": round(poisson_upper(count) / hours, 2) if hours > 0 else None,
        "nominal_runs_with_false_alarm": sorted(r["run"] for r in runs if r["false_alarms"] and r["label"] == NOMINAL),
        "faults": len(faults),
        "detected_share": round(len(caught) / len(faults), 3) if faults else None,
        "median_delay_s": round(statistics.median(delays), 2) if delays else None,
        "max_delay_s": max(delays) if delays else None,
        "top1_share": share("agent_b_first"),
        "top1_share_agent_a": share("agent_a"),
        "top1_share_after_check": share("agent_b_after_check"),
        "wrong_held_at_0_9": sorted(r["run"] for r in caught if (r.get("max_wrong_probability") or 0.0) >= 0.9),
        "turns_mean": round(statistics.fmean(t), 2) if (t := [r["turns"] for r in caught if r.get("turns")]) else None,
        "real_time_factor": round(log_s / wall_s, 1) if wall_s > 0 else None,
    }


class EmptyTopside:
    """Memory on an empty local store, the taxonomy, Agent A and Agent B: the parts the bench reuses."""

    def __enter__(self) -> Any:
        from aura.common.taxonomy import load_taxonomy
        from aura.lab.topside import MemoryFolder, Recorder, Topside

        self._tmp = tempfile.TemporaryDirectory(prefix="aura-bench-logs-")
        self._memory = MemoryFolder(Path(self._tmp.name), "empty").open()
        return Topside(self._memory, load_taxonomy(), Recorder())

    def __exit__(self, *_: object) -> None:
        self._memory.close()
        self._tmp.cleanup()


def bench_logs(folder: Path, *, commission: Sequence[str] | None = None, commissioner: Commissioner | None = None,
               only: Sequence[str] | None = None, agents: bool = True,
               progress: Callable[[str], None] | None = None) -> LogsFigures:
    """Every recording out of the box and, with a commissioner, on vehicles commissioned on the nominal ones
    (`commission`: their names; by default every nominal recording of the same frame)."""
    recordings = discover(folder)
    if only:
        unknown = set(only) - {r.name for r in recordings}
        if unknown:
            raise RecordingError(f"no recordings named {sorted(unknown)} in {folder}")
    chosen = [r for r in recordings if not only or r.name in only]
    names = set(commission) if commission else {r.name for r in recordings if r.nominal}
    pool = [r for r in recordings if r.name in names]
    with EmptyTopside() as parts:
        frames = {r.name: _frame(r) for r in chosen}
        shipped_runs = []
        for r in chosen:
            if progress:
                progress(f"shipped {r.name}")
            shipped_runs.append(measure_run(r, shipped(frames[r.name]), parts, agents=agents))
        out_of_box: SetupFigures = {**summarise(shipped_runs), "runs": shipped_runs}
        if commissioner is None:
            # no "commissioned" key in the figures spread at the top: mypy cannot see it, hence the cast
            return cast(LogsFigures, {"folder": str(folder), "shipped": out_of_box, **out_of_box, "setup": "shipped"})
        cache: dict[tuple[str, ...], Setup] = {}
        runs: list[RunFigures] = []
        for r in chosen:
            basis = tuple(sorted(p.name for p in pool if p.name != r.name and frames.get(p.name, _frame(p)) ==
                                 frames[r.name]))
            if not basis:
                runs.append({"run": r.name, "label": r.label, "setup": None, "log_s": 0.0, "nominal_s": 0.0,
                             "false_alarms": 0, "replay_x": None, "detected": False if not r.nominal else None,
                             "note": "no other nominal recording of its frame to commission on"})
                continue
            if basis not in cache:
                if progress:
                    progress(f"commissioning on {', '.join(basis)}")
                cache[basis] = commissioner([p for p in pool if p.name in basis], "+".join(basis))
            if progress:
                progress(f"commissioned {r.name}")
            runs.append(measure_run(r, cache[basis], parts, agents=agents))
        commissioned: SetupFigures = {**summarise([r for r in runs if r.get("setup")]), "runs": runs}
    return {"folder": str(folder), "shipped": out_of_box, "commissioned": commissioned, **commissioned,
            "setup": "commissioned"}


def _frame(recording: Recording) -> str:
    if recording.frame:
        return recording.frame
    from aura.services.twin.tlog import read_tlog

    samples = read_tlog(str(recording.path)).samples
    return next((s.frame for s in samples if s.frame), "vectored")


def run(quick: bool, seed: int, folder: Path | None = None, *, commission: Sequence[str] | None = None,
        shipped_only: bool = False, profiles: Path | None = None) -> LogsFigures:
    """The bench entry point: `folder` (by default the development recordings beside the checkout)."""
    del seed  # the recordings are what they are
    from rich.console import Console

    folder = folder or default_folder()
    if folder is None:
        raise RecordingError("give the folder of recordings (no development set found beside the checkout)")
    console = Console(stderr=True)
    commissioner = None if shipped_only else commissioning(quick, profiles)
    only = ("F1", "F4", "N2", "N3") if quick and (folder / "F1.tlog").is_file() else None
    return bench_logs(folder, commission=commission, commissioner=commissioner, only=only,
                      progress=console.log)


def commissioning(quick: bool = False, profiles: Path | None = None) -> Commissioner:
    """`aura commission`'s setup from nominal recordings (its profile kept in ``profiles`` if given)."""
    from aura.commission import setup_for

    return lambda logs, name: setup_for(logs, name, quick=quick, keep=profiles)


def default_folder() -> Path | None:
    """The development recordings, in the shared folder beside the checkout (as CI has them)."""
    here = Path(__file__).resolve()
    for candidate in (*(p / "shared/data/ardusub-sitl" for p in here.parents), Path("/work/shared/data/ardusub-sitl")):
        if candidate.is_dir():
            return candidate
    return None
