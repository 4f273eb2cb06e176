"""`aura agent-b` on the bus: characterisations and operator messages in, dialog turns and diagnoses out.

The thin adapter around :class:`~aura.services.agent_b.dialog.Dialogs`. Diagnoses are resent with a
backoff until memory acknowledges them; the session history is served to operator clients that start
late. Nothing here acts on the vehicle: the only control message is the operator's false alarm.
"""

import logging
import threading
import time
from pathlib import Path

from aura.common.backoff import Backoff, Retries
from aura.common.bus import Bus, Inbox, Message, open_bus
from aura.common.config import BusConfig
from aura.common.keys import session_id
from aura.common.logs import Throttled
from aura.common.schemas import (
    Characterisation,
    DiagnosisAck,
    DialogTurn,
    PayloadError,
    SearchHit,
    SearchQuery,
    SearchResult,
    decode,
    encode,
)
from aura.common.service import run_loop
from aura.common.taxonomy import load_taxonomy
from aura.services.agent_b.backend import Reasoner
from aura.services.agent_b.config import AgentBSettings
from aura.services.agent_b.dialog import Dialogs, Outbox
from aura.services.agent_b.joining import JoinRule
from aura.services.agent_b.store import FileStore

log = logging.getLogger("aura.agent_b")
SERVICE = "agent_b"


class KnowledgeSearch:
    """The agent's one tool: a text query to memory's knowledge queryable."""

    def __init__(self, bus: Bus, timeout: float) -> None:
        self.bus = bus
        self.timeout = timeout
        self._warn = Throttled(log)

    def __call__(self, text: str, k: int) -> list[SearchHit]:
        query = SearchQuery(vehicle=self.bus.vehicle, seq=self.bus.next_seq(), text=text, k=k)
        replies = self.bus.ask(self.bus.keys.knowledge_search, query, timeout=self.timeout)
        if not replies:
            self._warn.warning("silent", "no answer on %s (is memory up?); ranking without documents",
                               self.bus.keys.knowledge_search)
        hits: list[SearchHit] = []
        for raw in replies:
            try:
                result = decode(raw, SearchResult)
            except PayloadError as exc:
                self._warn.warning("bad", "ignored a knowledge reply: %s", exc)
                continue
            if result.error:
                self._warn.warning("error", "knowledge search answered with an error: %s", result.error)
            hits.extend(result.hits)
        return hits


class AgentB:
    """The service's loop state: the dialogs, the resends, and how each message is handled."""

    def __init__(self, bus: Bus, settings: AgentBSettings, reasoner: Reasoner) -> None:
        self.bus = bus
        self.keys = bus.keys
        plots = Path(settings.state_dir) / "plots"

        def picture(c: Characterisation, session: str) -> list[str]:
            from aura.common.plots import render_anomaly  # matplotlib: only when a session opens

            return [str(render_anomaly(c.anomaly, plots / f"{session_id(session, c.anomaly.id)}.png"))]

        self.dialogs = Dialogs(load_taxonomy(), reasoner, KnowledgeSearch(bus, settings.search_timeout),
                               FileStore(settings.state_dir), noise=settings.answer_noise,
                               knowledge_k=settings.knowledge_k, max_queries=settings.max_queries,
                               attach=picture if settings.plots else None,
                               join=JoinRule(settings.join_similarity, settings.join_quiet_s))
        # each unacknowledged diagnosis: sent at once, then again after a doubling wait
        self.resender: Retries[str] = Retries(Backoff(settings.resend_initial, 2.0, settings.resend_max))
        now = time.monotonic()
        for diagnosis in self.dialogs.unacked():
            self.resender.add(diagnosis.session, now)  # a restart sends what was still unacknowledged
        self._warn = Throttled(log)
        open_count = sum(1 for s in self.dialogs.sessions.values() if s.is_open)
        log.info("agent_b: %d sessions on disk (%d open, %d diagnoses awaiting memory)",
                 len(self.dialogs.sessions), open_count, len(self.dialogs.unacked()))

    def handle(self, message: Message) -> None:
        try:
            self._handle(message)
        except PayloadError as exc:
            # One line per kind of bad input, not one per payload: a broken publisher can be chatty.
            self._warn.warning(f"payload:{message.tag}", "ignored a payload on %s: %s", message.key, exc)

    def _handle(self, message: Message) -> None:
        if message.tag == "characterisation":
            c = decode(message.payload, Characterisation)
            self.publish(self.dialogs.on_characterisation(c))
        elif message.tag == "operator":
            session = self.keys.session_of(message.key)
            try:
                turn = decode(message.payload, DialogTurn)
            except PayloadError as exc:
                self.publish(self.dialogs.refuse(session, message.payload, str(exc)))  # its sender learns why
                raise
            self.publish(self.dialogs.on_operator(turn, session))
        elif message.tag == "ack":
            ack = decode(message.payload, DiagnosisAck)
            session = self.keys.session_of(message.key) or ack.session
            if self.dialogs.on_ack(ack, session):
                self.resender.done(session)
                log.info("memory stored session %s as case %s", session, ack.case_id)
        elif message.tag == "history" and message.query is not None:
            self.answer_history(message)

    def answer_history(self, message: Message) -> None:
        assert message.query is not None
        # One reply per turn on the session's history key: clients ask without consolidation.
        wanted = self.keys.session_of(message.key) or "*"
        turns = self.dialogs.history(None if "*" in wanted else wanted)
        for turn in turns:
            message.query.reply(self.keys.dialog_history(turn.session), encode(turn))

    def publish(self, out: Outbox) -> None:
        for turn in out.turns:
            self.bus.put(self.keys.dialog_agent(turn.session), turn)
        for control in out.controls:
            self.bus.put(self.keys.detector_control, control)
            log.info("told the detector: false alarm on anomaly %s", control.anomaly_id)
        now = time.monotonic()
        for diagnosis in out.diagnoses:
            self.resender.add(diagnosis.session, now)
        self.tick(now)

    def tick(self, now: float) -> None:
        pending = {d.session: d for d in self.dialogs.unacked()}
        for session in self.resender.due(now):
            diagnosis = pending.get(session)
            if diagnosis is None:
                self.resender.done(session)
                continue
            self.bus.put(self.keys.diagnosis, diagnosis)
            log.debug("sent the diagnosis of session %s", session)


def serve(settings: AgentBSettings, bus_config: BusConfig, reasoner: Reasoner, stop: threading.Event,
          ready: threading.Event | None = None) -> None:
    with open_bus(bus_config, SERVICE) as bus:
        inbox = Inbox()  # declared first: what arrives while the sessions load waits in the inbox
        bus.subscribe(bus.keys.characterisation, inbox, tag="characterisation")
        bus.subscribe(bus.keys.dialog_operator_all, inbox, tag="operator")
        bus.subscribe(bus.keys.diagnosis_ack_all, inbox, tag="ack")
        bus.serve(bus.keys.dialog_history_all, inbox, tag="history")
        agent = AgentB(bus, settings, reasoner)
        agent.publish(agent.dialogs.resume())
        log.info("agent_b serving on %s (backend %s)", bus.keys.root, type(reasoner).__name__)
        if ready is not None:
            ready.set()
        run_loop(inbox, agent.handle, stop, log, tick=agent.tick, tick_interval=0.25)
