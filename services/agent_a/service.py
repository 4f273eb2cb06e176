"""Agent A on the bus: ``<root>/anomaly`` in, ``<root>/memory/search`` asked, ``<root>/characterisation`` out."""

import logging
import threading
from collections import OrderedDict

import zenoh

from aura.common.bus import Bus, Inbox, Message, open_bus
from aura.common.config import BusConfig
from aura.common.logs import Throttled
from aura.common.schemas import Anomaly, DialogTurn, PayloadError, SearchQuery, decode
from aura.common.service import run_loop
from aura.common.taxonomy import load_taxonomy
from aura.reasoning import label_models
from aura.services.agent_a.characterise import Chat, cases_from_replies, characterise
from aura.services.agent_a.config import AgentASettings
from aura.services.agent_a.sessions import OpenSessions

SERVICE = "agent_a"
log = logging.getLogger("aura.agent_a")


class AgentA:
    """The service's state: the sessions it saw open and the anomalies it already characterised."""

    def __init__(self, bus: Bus, settings: AgentASettings, chat: Chat | None, inbox: Inbox | None = None) -> None:
        self.bus = bus
        self.inbox = inbox
        self.settings = settings
        self.chat = chat
        self.taxonomy = load_taxonomy()
        self.sessions = OpenSessions()
        self.seen: OrderedDict[str, None] = OrderedDict()
        self.problems = Throttled(log)

    def handle(self, message: Message) -> None:
        try:
            if message.tag == "dialog":
                self.sessions.on_turn(decode(message.payload, DialogTurn))
            elif message.tag == "anomaly":
                self.on_anomaly(decode(message.payload, Anomaly))
        except PayloadError as exc:
            self.problems.warning(f"payload:{message.tag}", "ignored a payload on %s: %s", message.key, exc)

    def on_anomaly(self, anomaly: Anomaly) -> None:
        key = f"{anomaly.vehicle}/{anomaly.id}"
        if key in self.seen:
            return  # the same anomaly again (a republish): one characterisation each
        self.seen[key] = None
        while len(self.seen) > self.settings.seen_anomalies:
            self.seen.popitem(last=False)
        query = SearchQuery(vehicle=anomaly.vehicle, t=anomaly.t, seq=self.bus.next_seq(), anomaly=anomaly,
                            k=self.settings.k)
        try:
            replies = self.bus.ask(self.bus.keys.memory_search, query, timeout=self.settings.search_timeout_s)
            cases, problem = cases_from_replies(replies, self.settings.search_timeout_s, anomaly)
            models = label_models.from_replies(replies)
        except zenoh.ZError as exc:  # the query itself failed: characterise all the same
            cases, problem, models = [], f"memory query failed: {exc}", []
        if problem:
            self.problems.warning("memory", "characterising anomaly %s without past cases: %s", anomaly.id, problem)
        waiting = len(self.inbox) if self.inbox is not None else 0  # an upper bound: dialog turns count too
        skip = f"{waiting} messages waiting" if self.chat and waiting > self.settings.max_backlog_for_llm else None
        result = characterise(anomaly, cases, self.chat, settings=self.settings, taxonomy=self.taxonomy,
                              memory_problem=problem, session=self.sessions.for_vehicle(anomaly.vehicle),
                              seq=self.bus.next_seq(), skip_llm=skip, models=models)
        self.bus.put(self.bus.keys.characterisation, result)
        log.info("anomaly %s characterised by %s in %.0f ms%s%s", anomaly.id, result.backend, result.elapsed_ms,
                 f", suspected {result.suspected.label}" if result.suspected else "",
                 f", joins session {result.session}" if result.session else "")


def serve(settings: AgentASettings, bus_config: BusConfig, chat: Chat | None, stop: threading.Event) -> None:
    """Run until ``stop`` is set (SIGINT or SIGTERM in the CLI)."""
    probe = getattr(chat, "probe", None)
    problem = probe() if callable(probe) else None
    if problem:
        log.warning("%s: %s; each anomaly will fall back to the deterministic rules until it is fixed",
                    getattr(chat, "label", "the LLM"), problem)
    with open_bus(bus_config, SERVICE) as bus:
        inbox = Inbox()
        agent = AgentA(bus, settings, chat, inbox)
        # sessions first: an anomaly heard at all is heard after the dialog turns published before it
        bus.subscribe(bus.keys.dialog_agent("*"), inbox, tag="dialog")
        bus.subscribe(bus.keys.anomaly, inbox, tag="anomaly")
        log.info("agent_a up: %s on %s, %s", bus.keys.anomaly, bus.keys.characterisation,
                 chat.label if chat else "rules (deterministic)")
        run_loop(inbox, agent.handle, stop, log)
