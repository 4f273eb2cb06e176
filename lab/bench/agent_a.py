"""Agent A's figures: the rules backend's latency, and the time from an Ollama timeout to the fallback answer.

``agent_a_ms_p95``   a characterisation by the rules backend (target: at most 50 ms)
``fallback_s``       from the configured LLM timeout to the deterministic characterisation on the bus, the
                     LLM being the fake Ollama server in slow mode (target: at most 1 s)
"""

import random
import statistics
import threading
import time
import uuid
from typing import Any, TypedDict

from rich.progress import track

from aura.common.bus import free_port
from aura.common.config import BusConfig
from aura.common.llm import LLMSettings, StructuredChat
from aura.common.schemas import Anomaly, RetrievedCase
from aura.common.taxonomy import load_taxonomy
from aura.lab.fakes.ollama_server import OllamaServer
from aura.lab.fakes.samples import TYPICAL, build, jittered
from aura.services.agent_a.characterise import characterise
from aura.services.agent_a.config import AgentASettings


def _p95(values: list[float]) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, round(0.95 * (len(ordered) - 1)))]


def _anomaly(rng: random.Random, n: int) -> tuple[Anomaly, list[RetrievedCase]]:
    label = rng.choice(sorted(TYPICAL))
    rows = jittered(TYPICAL[label], rng)
    cases = []
    if rng.random() < 0.5:  # half the anomalies meet a populated memory
        cases = [RetrievedCase(case_id=f"case-{n}-{i}", label=rng.choice([label, *sorted(TYPICAL)]),
                               score=rng.uniform(0.2, 0.95), lesson="a distilled lesson") for i in range(3)]
    return build(rows, anomaly_id=f"bench-{n}", shares=rng.random() < 0.8), cases


class RulesLatency(TypedDict):
    agent_a_ms_p50: float
    agent_a_ms_p95: float
    agent_a_ms_max: float


class LLMLatency(TypedDict):
    agent_a_llm_overhead_ms_p95: float


class FallbackFigures(TypedDict):
    fallback_s: float
    fallback_s_mean: float
    fallback_total_s: float
    fallback_timeout_s: float


class AgentAFigures(RulesLatency, LLMLatency, FallbackFigures):
    """What `aura bench agents` measures of Agent A (figures in ms and s, to 4 decimals)."""

    agent_a_samples: int
    agent_a_targets: dict[str, float]


def rules_latency(n: int, seed: int) -> RulesLatency:
    rng = random.Random(seed)
    taxonomy = load_taxonomy()
    settings = AgentASettings()
    samples = [_anomaly(rng, i) for i in range(n)]
    characterise(*samples[0], None, settings=settings, taxonomy=taxonomy)  # warm caches (prompts, taxonomy)
    ms = []
    for anomaly, cases in track(samples, description="agent_a rules", transient=True):
        start = time.perf_counter()
        characterise(anomaly, cases, None, settings=settings, taxonomy=taxonomy)
        ms.append((time.perf_counter() - start) * 1000.0)
    return {"agent_a_ms_p50": round(statistics.median(ms), 4), "agent_a_ms_p95": round(_p95(ms), 4),
            "agent_a_ms_max": round(max(ms), 4)}


def llm_latency(n: int, seed: int) -> LLMLatency:
    """The ollama path's own overhead: the real client against the fake server answering at once."""
    rng = random.Random(seed)
    ms = []
    with OllamaServer() as server:
        chat = StructuredChat(LLMSettings(backend="ollama", timeout_s=5.0), host=server.host)
        for i in track(range(n), description="agent_a ollama (fake)", transient=True):
            anomaly, cases = _anomaly(rng, i)
            result = characterise(anomaly, cases, chat)
            if not result.backend.startswith("ollama"):
                raise RuntimeError(f"the fake server's answer was not used: {result.backend}")
            ms.append(result.elapsed_ms)
        chat.close()
    return {"agent_a_llm_overhead_ms_p95": round(_p95(ms), 4)}


def _heard(bus: Any, inbox: Any, anomaly: Anomaly, timeout_s: float) -> bool:
    """Publish ``anomaly`` once and wait a little longer than the LLM timeout for its characterisation."""
    from aura.common.bus import reply
    from aura.common.schemas import Characterisation, SearchResult, decode

    bus.put(bus.keys.anomaly, anomaly)
    end = time.monotonic() + timeout_s + 2.0
    while time.monotonic() < end:
        message = inbox.get(timeout=0.05)
        if message is None:
            continue
        if message.tag == "search" and message.query is not None:
            reply(message.query, SearchResult(hits=[]))
        elif message.tag == "out" and decode(message.payload, Characterisation).anomaly.id == anomaly.id:
            return True
    return False


def fallback_on_bus(timeout_s: float, runs: int, seed: int) -> FallbackFigures:
    """Anomaly published → characterisation received, the LLM never answering; minus the LLM's timeout.

    Agent A's service runs in this process on a real Zenoh session; a stand-in memory answers at once
    with no hits, so the figure is the LLM timeout's cost alone.
    """
    from aura.common.bus import Inbox, open_bus, reply
    from aura.common.schemas import Characterisation, SearchResult, decode
    from aura.services.agent_a.service import serve

    port, root = free_port(), f"bench{uuid.uuid4().hex[:8]}/aura"
    agent_bus = BusConfig(listen=[f"tcp/127.0.0.1:{port}"], root=root)
    peer_bus = BusConfig(connect=[f"tcp/127.0.0.1:{port}"], root=root)
    rng = random.Random(seed)
    overshoot: list[float] = []
    totals: list[float] = []
    with OllamaServer(mode="slow", delay_s=timeout_s + 30.0) as server:
        settings = AgentASettings(llm=LLMSettings(backend="ollama", timeout_s=timeout_s))
        chat = StructuredChat(settings.llm, host=server.host)
        stop = threading.Event()
        worker = threading.Thread(target=serve, args=(settings, agent_bus, chat, stop), daemon=True)
        worker.start()
        try:
            with open_bus(peer_bus, "memory") as bus:
                inbox = Inbox()
                bus.subscribe(bus.keys.characterisation, inbox, tag="out")
                bus.serve(bus.keys.memory_search, inbox, tag="search")
                deadline = time.monotonic() + 30.0
                while "agent_a" not in bus.alive(timeout=0.5):
                    if time.monotonic() > deadline:
                        raise RuntimeError("agent_a did not come up")
                # its subscribers come just after its liveliness token: repeat a warm-up until it is heard
                warm, _ = _anomaly(rng, -1)
                while not _heard(bus, inbox, warm, timeout_s):
                    if time.monotonic() > deadline + 60.0:
                        raise RuntimeError("agent_a never answered the warm-up anomaly")
                for i in track(range(runs), description="agent_a fallback", transient=True):
                    anomaly, _ = _anomaly(rng, i)
                    start = time.monotonic()
                    bus.put(bus.keys.anomaly, anomaly)
                    got = None
                    while got is None and time.monotonic() - start < timeout_s + 30.0:
                        message = inbox.get(timeout=0.05)
                        if message is None:
                            continue
                        if message.tag == "search" and message.query is not None:
                            reply(message.query, SearchResult(hits=[]))
                        elif message.tag == "out":
                            c = decode(message.payload, Characterisation)
                            got = c if c.anomaly.id == anomaly.id else None
                    if got is None or not got.backend.startswith("rules (deterministic, fallback"):
                        raise RuntimeError(f"no fallback characterisation for run {i}")
                    total = time.monotonic() - start
                    totals.append(total)
                    overshoot.append(total - timeout_s)
        finally:
            stop.set()
            worker.join(timeout=10.0)
            chat.close()
    return {"fallback_s": round(max(overshoot), 4), "fallback_s_mean": round(statistics.fmean(overshoot), 4),
            "fallback_total_s": round(max(totals), 4), "fallback_timeout_s": round(timeout_s, 4)}


def run(quick: bool, seed: int) -> AgentAFigures:
    n = 200 if quick else 2000
    return {**rules_latency(n, seed), **llm_latency(20 if quick else 200, seed),
            **fallback_on_bus(timeout_s=0.5 if quick else 2.0, runs=2 if quick else 5, seed=seed),
            "agent_a_samples": n, "agent_a_targets": {"agent_a_ms_p95": 50.0, "fallback_s": 1.0}}
