"""The topside in one process: memory on a local store, Agent A and Agent B's dialogs, as the services run
them, with every payload they exchange and every LLM prompt recorded (for a bench's leak check).

`Topside(memory, taxonomy, Recorder())` characterises an anomaly (`characterise`, with the cases memory
finds), holds Agent B's dialog with an operator until a diagnosis (`dialog`), and distils it (`distil`);
`MemoryFolder(root, name).open()` gives it a fresh memory.
"""

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import msgspec

from aura.common.schemas import (
    Anomaly,
    Characterisation,
    Diagnosis,
    DiagnosisAck,
    DialogTurn,
    Envelope,
    SearchHit,
    SearchQuery,
    encode,
)
from aura.common.taxonomy import Taxonomy
from aura.lab.evaluation import ScriptedOperator


@dataclass
class Recorder:
    """Every payload on the (in-process) bus and every prompt, kept as text for the leak check."""

    payloads: list[tuple[str, str]] = field(default_factory=list)  # (key, text)
    prompts: list[str] = field(default_factory=list)

    def put(self, key: str, payload: Envelope) -> None:
        self.payloads.append((key, msgspec.json.encode(payload).decode()))

    def leaks(self, secrets: tuple[list[str], list[str]]) -> list[str]:
        """Where a secret appears: `anywhere` in any payload or prompt, `vehicle_side` (labels) in what reaches
        the agents from the vehicle (telemetry and anomaly)."""
        anywhere, vehicle_side = secrets
        found = []
        for key, text in self.payloads:
            found += [f"{key} carries {secret!r}" for secret in anywhere if secret and secret in text]
            if key.endswith(("telemetry/real", "telemetry/twin", "anomaly")):
                found += [f"{key} carries the label {label!r}" for label in vehicle_side if label in text]
        for prompt in self.prompts:
            found += [f"a prompt carries {secret!r}" for secret in anywhere if secret and secret in prompt]
        return found


@dataclass
class RecordingChat:
    """An LLM chat whose every prompt goes to the recorder before it goes to the model."""

    chat: Any
    recorder: Recorder
    label: str = ""
    model: str = ""

    def __post_init__(self) -> None:
        self.label, self.model = self.chat.label, self.chat.model

    def ask(self, system: str, user: str, answer_type: Any, validate: Any = None) -> Any:
        self.recorder.prompts += [system, user]
        return self.chat.ask(system, user, answer_type, validate)


@dataclass
class Topside:
    """The real parts of the topside, in-process: memory on a local store, Agent A, Agent B's dialogs; every
    payload they exchange and every prompt goes to the recorder."""

    memory: Any
    taxonomy: Taxonomy
    recorder: Recorder
    agent_a_chat: Any = None
    agent_b_chat: Any = None
    models: list[Any] = field(default_factory=list)

    def cases(self, anomaly: Anomaly) -> list[Any]:
        from aura.services.agent_a.characterise import cases_from_replies

        query = SearchQuery(vehicle=anomaly.vehicle, t=anomaly.t, anomaly=anomaly, k=3)
        self.recorder.put("aura/memory/search", query)
        result = self.memory.search("cases", query)
        self.recorder.put("aura/memory/search", result)
        found, _problem = cases_from_replies([encode(result)], 1.0, anomaly)
        self.models = list(result.models)  # what memory's cases taught, as its reply carries it to Agent A
        return found

    def knowledge(self, text: str, k: int) -> list[SearchHit]:
        query = SearchQuery(text=text, k=k)
        self.recorder.put("aura/knowledge/search", query)
        result = self.memory.search("knowledge", query)
        self.recorder.put("aura/knowledge/search", result)
        hits: list[SearchHit] = result.hits
        return hits

    def characterise(self, anomaly: Anomaly) -> Characterisation:
        from aura.services.agent_a.characterise import characterise
        from aura.services.agent_a.config import AgentASettings

        chat = RecordingChat(self.agent_a_chat, self.recorder) if self.agent_a_chat else None
        cases = self.cases(anomaly)
        characterisation = characterise(anomaly, cases, chat, settings=AgentASettings(), taxonomy=self.taxonomy,
                                        models=self.models)
        self.recorder.put("aura/characterisation", characterisation)
        return characterisation

    def dialog(self, characterisation: Characterisation, operator: ScriptedOperator) -> tuple[
            DialogTurn | None, Diagnosis | None, list[str]]:
        """Agent B and the operator until a diagnosis (or the turn limit): first agent turn, diagnosis."""
        from aura.services.agent_b.backend import Reasoner, RulesReasoner
        from aura.services.agent_b.dialog import Dialogs, RamSessionStore
        from aura.services.agent_b.llm_backend import LLMReasoner

        reasoner: Reasoner = (LLMReasoner(RecordingChat(self.agent_b_chat, self.recorder))
                              if self.agent_b_chat else RulesReasoner())
        dialogs = Dialogs(self.taxonomy, reasoner, self.knowledge, RamSessionStore())
        outbox = dialogs.on_characterisation(characterisation)
        first = outbox.turns[0] if outbox.turns else None
        backends = [t.backend or "" for t in outbox.turns]
        while outbox.turns and not outbox.diagnoses:
            turn = outbox.turns[-1]
            self.recorder.put(f"aura/dialog/{turn.session}/agent", turn)
            reply = operator.respond(turn)
            if reply is None:
                break
            self.recorder.put(f"aura/dialog/{turn.session}/operator", reply)
            outbox = dialogs.on_operator(reply)
            backends += [t.backend or "" for t in outbox.turns]
        for turn in outbox.turns:
            self.recorder.put(f"aura/dialog/{turn.session}/agent", turn)
        diagnosis = outbox.diagnoses[0] if outbox.diagnoses else None
        if diagnosis is not None:
            self.recorder.put("aura/diagnosis", diagnosis)
        return first, diagnosis, backends

    def distil(self, diagnosis: Diagnosis) -> DiagnosisAck:
        ack: DiagnosisAck = self.memory.on_diagnosis(diagnosis)
        self.recorder.put(f"aura/diagnosis/ack/{diagnosis.session}", ack)
        return ack


@dataclass
class MemoryFolder:
    """A fresh memory in a folder of its own (the embedded local Qdrant store)."""

    root: Path
    name: str

    def open(self) -> Any:
        from aura.services.memory.config import MemorySettings
        from aura.services.memory.core import Memory

        memory = Memory(msgspec.convert({"data_dir": str(self.root / self.name)}, MemorySettings))
        if not memory.open():
            raise RuntimeError(f"memory store in {self.root / self.name} did not open: {memory.store_error}")
        return memory
