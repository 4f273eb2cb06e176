"""`aura memory` on the bus: diagnoses in and acknowledged, searches answered on two queryables.

The thin adapter around :class:`~aura.services.memory.core.Memory`, which is the only thing that opens the
store. Every query gets an answer, an error one if need be, so that an asking agent never waits out its
timeout; a diagnosis is acknowledged on ``<root>/diagnosis/ack/<session>`` once it is durably stored.
"""

import logging
import threading
from concurrent.futures import Future, ThreadPoolExecutor

from aura.common.bus import Bus, Inbox, Message, open_bus, reply
from aura.common.config import BusConfig
from aura.common.logs import Throttled
from aura.common.schemas import Diagnosis, DiagnosisAck, PayloadError, SearchQuery, SearchResult, decode
from aura.common.service import run_loop
from aura.services.memory.core import Memory
from aura.services.memory.store import Kind

log = logging.getLogger("aura.memory")
SERVICE = "memory"
PLOTS_WAITING = 4  # pictures queued at most; past that a session's is left to be drawn when it comes again


class MemoryService:
    def __init__(self, bus: Bus, memory: Memory, inbox: Inbox, painter: ThreadPoolExecutor) -> None:
        self.bus = bus
        self.memory = memory
        self.inbox = inbox
        # Residual pictures are drawn on a thread of their own: queries must not wait for matplotlib.
        self.painter = painter
        self._painting: set[str] = set()  # sessions whose picture is queued or being drawn
        self._warn = Throttled(log)

    def handle(self, message: Message) -> None:
        if message.tag == "diagnosis":
            self.on_diagnosis(message)
        elif message.tag == "plotted":
            self.memory.set_plot(message.key, message.payload.decode())
        elif message.tag in ("cases", "knowledge") and message.query is not None:
            kind: Kind = "cases" if message.tag == "cases" else "knowledge"
            self.on_query(kind, message)

    def _ack(self, ack: DiagnosisAck) -> None:
        ack.seq = self.bus.next_seq()
        self.bus.put(self.bus.keys.diagnosis_ack(ack.session), ack)

    def on_diagnosis(self, message: Message) -> None:
        try:
            diagnosis = decode(message.payload, Diagnosis)
        except PayloadError as exc:
            self._warn.warning("bad-diagnosis", "ignored a diagnosis on %s: %s", message.key, exc)
            nack = self.memory.ack_for_unreadable(message.payload, str(exc))
            if nack is not None:
                self._ack(nack)
            return
        self._ack(self.memory.on_diagnosis(diagnosis))
        if diagnosis.session in self._painting or not self.memory.needs_plot(diagnosis.session):
            return
        if len(self._painting) >= PLOTS_WAITING:  # a bounded queue: a storm of diagnoses must not pile up work
            self._warn.warning("plots-full", "no residual picture for session %s now: %d are being drawn",
                               diagnosis.session, len(self._painting))
            return
        self._painting.add(diagnosis.session)
        self.painter.submit(self.memory.render_plot, diagnosis).add_done_callback(
            lambda done: self._plotted(diagnosis.session, done))

    def _plotted(self, session: str, done: "Future[str | None]") -> None:
        self._painting.discard(session)  # a set's discard is atomic: safe from the painter's thread
        if done.cancelled():
            return
        if (failed := done.exception()) is not None:
            self._warn.warning("plot", "no residual picture for session %s: %r", session, failed)
            return
        if (name := done.result()) is not None:  # back to the loop, which alone writes the archive
            self.inbox.put(Message(tag="plotted", key=session, payload=name.encode()))

    def on_query(self, kind: Kind, message: Message) -> None:
        assert message.query is not None
        try:
            query = decode(message.payload, SearchQuery)
        except PayloadError as exc:
            self._warn.warning(f"bad-query-{kind}", "malformed query on %s: %s", message.key, exc)
            result = SearchResult(vehicle=self.bus.vehicle, error=f"malformed query: {exc}")
        else:
            result = self.memory.search(kind, query)
        result.seq = self.bus.next_seq()
        reply(message.query, result)

    def tick(self, _now: float) -> None:
        if self.memory.store is None:
            self.memory.open()  # a locked or unreadable store may have come free


def serve(memory: Memory, bus_config: BusConfig, stop: threading.Event, ready: threading.Event | None = None) -> None:
    with open_bus(bus_config, SERVICE) as bus:
        inbox = Inbox()  # declared first: what arrives while the store opens waits in the inbox
        bus.subscribe(bus.keys.diagnosis, inbox, tag="diagnosis")
        bus.serve(bus.keys.memory_search, inbox, tag="cases")
        bus.serve(bus.keys.knowledge_search, inbox, tag="knowledge")
        memory.open()
        with ThreadPoolExecutor(max_workers=1, thread_name_prefix="memory-plots") as painter:
            service = MemoryService(bus, memory, inbox, painter)
            log.info("memory serving %s and %s", bus.keys.memory_search, bus.keys.knowledge_search)
            if ready is not None:
                ready.set()
            try:
                run_loop(inbox, service.handle, stop, log, tick=service.tick, tick_interval=memory.settings.retry_s)
            finally:
                painter.shutdown(wait=True)
                for message in inbox.drain():
                    if message.tag == "plotted":
                        service.handle(message)
                memory.close()
