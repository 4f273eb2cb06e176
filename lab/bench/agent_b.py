"""`aura bench agents`, Agent B's part: how long a dialog turn takes on the rules backend, and the dialogs' length.

Each fault of the taxonomy is characterised as Agent A would (facts only: a first encounter; or naming
the cause from a past case: after distillation). Agent B opens a session, grounded in a small in-memory
knowledge collection, and an honest operator answers every check it asks for until the leading cause
passes the paper's 90 % (or no check is left), then confirms it. Every agent turn is timed, persistence
to a real state directory included. One more session runs on the ollama path against the fake Ollama
server in its slow mode, to time the step from the LLM's deadline to the deterministic answer.
"""

import random
import statistics
import tempfile
import time
from collections.abc import Callable
from typing import TypedDict

from rich.progress import Progress

from aura.common.schemas import Confirmation, DialogTurn, SearchHit
from aura.common.taxonomy import Taxonomy, load_taxonomy
from aura.lab.fakes.examples import characterisation_for
from aura.services.agent_b.backend import RulesReasoner
from aura.services.agent_b.dialog import Dialogs, answer_turn
from aura.services.agent_b.store import FileStore

CONFIRM_AT = 0.9  # the paper ends a dialog at over 90 % operator confidence
MAX_TURNS = 10
TURN_TARGET_MS = 200.0  # issue 6: an Agent B turn on the rules backend
FALLBACK_TARGET_S = 1.0  # issue 6: from an Ollama timeout to the deterministic answer


def library(taxonomy: Taxonomy) -> Callable[[str, int], list[SearchHit]]:
    """A stand-in for memory's knowledge search: documents made of the taxonomy, ranked by shared words."""
    docs = []
    for fault in taxonomy.faults.values():
        for n, source in enumerate(fault.sources):
            text = f"{fault.title}. {fault.description} {fault.pattern}"
            docs.append((f"{fault.label}-{n}", source, text, set(text.lower().split())))

    def search(query: str, k: int) -> list[SearchHit]:
        words = set(query.lower().split())
        scored = sorted(((len(words & w) / (len(words) or 1), i, s, t) for i, s, t, w in docs), reverse=True)
        return [SearchHit(id=i, score=score, payload={"source": s, "text": t}) for score, i, s, t in scored[:k]]

    return search


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    if not ordered:
        return 0.0
    index = min(len(ordered) - 1, max(0, round(q / 100.0 * (len(ordered) - 1))))
    return ordered[index]


def _dialog(dialogs: Dialogs, label: str, seed: int, primed: bool, timings: list[float]) -> tuple[int, bool]:
    """One session to its confirmation; (operator turns, whether the confirmed cause was the true one)."""
    taxonomy = dialogs.taxonomy
    c = characterisation_for(label, taxonomy, seed, anomaly_id=f"b{seed}-{label}-{int(primed)}", primed=primed)
    start = time.perf_counter()
    out = dialogs.on_characterisation(c)
    timings.append((time.perf_counter() - start) * 1000.0)
    turn = out.turns[-1]
    sid = turn.session
    for n in range(1, MAX_TURNS):
        if turn.hypotheses[0].probability >= CONFIRM_AT or turn.check is None:
            break
        value = taxonomy.check(turn.check).expected_answer(label)
        start = time.perf_counter()
        out = dialogs.on_operator(answer_turn(sid, turn.check, value, turn=2 * n - 1, t=c.t))
        timings.append((time.perf_counter() - start) * 1000.0)
        turn = out.turns[-1]
    leader = turn.hypotheses[0].label
    start = time.perf_counter()
    out = dialogs.on_operator(DialogTurn(session=sid, turn=99, who="operator", kind="confirm",
                                         confirm=Confirmation(label=leader), t=c.t))
    timings.append((time.perf_counter() - start) * 1000.0)
    return out.diagnoses[0].turns, leader == label


def fallback_seconds(timeout: float) -> float:
    """Seconds beyond the LLM's deadline until Agent B's deterministic turn is ready (fake slow Ollama)."""
    from aura.common.llm import LLMSettings, StructuredChat
    from aura.lab.fakes.ollama_server import OllamaServer
    from aura.services.agent_b.dialog import RamSessionStore
    from aura.services.agent_b.llm_backend import LLMReasoner

    taxonomy = load_taxonomy()
    with OllamaServer(mode="slow", delay_s=timeout + 5.0) as server:
        chat = StructuredChat(LLMSettings(backend="ollama", model="gemma3:27b", timeout_s=timeout), host=server.host)
        dialogs = Dialogs(taxonomy, LLMReasoner(chat), library(taxonomy), RamSessionStore())
        start = time.perf_counter()
        out = dialogs.on_characterisation(characterisation_for("tether_snag", taxonomy, 0))
        elapsed = time.perf_counter() - start
        chat.close()
    if not out.turns or "fallback" not in (out.turns[0].backend or ""):
        raise RuntimeError("the slow LLM was not replaced by the rules backend")
    return max(0.0, elapsed - timeout)


class AgentBFigures(TypedDict):
    """What `aura bench agents` measures of Agent B."""

    agent_b_turn_ms_p95: float
    agent_b_turn_ms_p50: float
    agent_b_turn_ms_max: float
    agent_b_turns_timed: int
    agent_b_sessions: int
    agent_b_dialog_turns_first_encounter: float
    agent_b_dialog_turns_primed: float
    agent_b_diagnosis_accuracy: float
    agent_b_llm_timeout_s: float
    agent_b_fallback_s: float
    agent_b_targets: dict[str, float]


def run(quick: bool, seed: int) -> AgentBFigures:
    taxonomy = load_taxonomy()
    seeds = [seed] if quick else [seed + i for i in range(5)]
    plan = [(label, s, primed) for s in seeds for label in taxonomy.labels for primed in (False, True)]
    random.Random(seed).shuffle(plan)
    timings: list[float] = []
    turns: dict[bool, list[int]] = {False: [], True: []}
    correct = 0
    with tempfile.TemporaryDirectory(prefix="aura-bench-agent-b-") as state, Progress(transient=True) as progress:
        dialogs = Dialogs(taxonomy, RulesReasoner(), library(taxonomy), FileStore(state))
        task = progress.add_task("Agent B dialogs (rules)", total=len(plan))
        for label, s, primed in plan:
            n, ok = _dialog(dialogs, label, s, primed, timings)
            turns[primed].append(n)
            correct += ok
            progress.advance(task)
    timeout = 0.5 if quick else 1.0
    return {
        "agent_b_turn_ms_p95": round(percentile(timings, 95), 3),
        "agent_b_turn_ms_p50": round(percentile(timings, 50), 3),
        "agent_b_turn_ms_max": round(max(timings), 3),
        "agent_b_turns_timed": len(timings),
        "agent_b_sessions": len(plan),
        "agent_b_dialog_turns_first_encounter": round(statistics.mean(turns[False]), 2),
        "agent_b_dialog_turns_primed": round(statistics.mean(turns[True]), 2),
        "agent_b_diagnosis_accuracy": round(correct / len(plan), 3),
        "agent_b_llm_timeout_s": timeout,
        "agent_b_fallback_s": round(fallback_seconds(timeout), 3),
        "agent_b_targets": {"agent_b_turn_ms_p95": TURN_TARGET_MS, "agent_b_fallback_s": FALLBACK_TARGET_S},
    }
