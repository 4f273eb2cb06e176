"""Agent B's dialog sessions: pure logic, payloads in and payloads out.

A session opens on a characterisation, grounds itself in the knowledge collection, ranks causes and
asks the operator for the catalogue check that best separates them. The operator's messages are
events replayed over the ranking, so the belief at any turn follows from what was persisted. Only the
operator's typed commands (confirm, reject, false alarm) change a session's course; free text is
weighed as data, and no step acts on the vehicle.
"""

import itertools
import logging
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Literal, Protocol

import msgspec

from aura import reasoning
from aura.common.keys import session_id as session_id  # noqa: PLC0414 (still named from here by its callers)
from aura.common.logs import Throttled
from aura.common.schemas import (
    Characterisation,
    CharacterisationSummary,
    CheckAnswer,
    Confirmation,
    Control,
    Diagnosis,
    DiagnosisAck,
    DialogTurn,
    Hypothesis,
    RootCause,
    SearchHit,
)
from aura.common.taxonomy import UNKNOWN, Taxonomy
from aura.reasoning import label_models
from aura.services.agent_b.backend import Reasoner, TextKind
from aura.services.agent_b.joining import JoinRule, session_to_join
from aura.services.agent_b.refusals import Refusals, closed_reply, sender_of
from aura.services.agent_b.rules import Grounding, Ranking
from aura.services.agent_b.rules import prior as rules_prior
from aura.services.agent_b.settled import settled
from aura.services.agent_b.taught import taught_check
from aura.services.agent_b.uncatalogued import describing_check
from aura.services.agent_b.unexplained import unexplained

log = logging.getLogger("aura.agent_b")

MAX_HYPOTHESES = 5
MAX_EVIDENCE = 6
LESSON_QUOTE = 200  # characters of the operator's own words kept in a lesson
RECENT_CONCLUDED = 20  # concluded sessions a client starting up is shown (one session: always all of it)
Searcher = Callable[[str, int], list[SearchHit]]


# --- persisted state ----------------------------------------------------------------------------------


class AnswerEvent(msgspec.Struct, tag="answer", kw_only=True):
    check: str
    value: str


class FactorEvent(msgspec.Struct, tag="factors", kw_only=True):
    kind: str  # "context" or "challenge"
    factors: dict[str, float]
    note: str = ""


class RejectEvent(msgspec.Struct, tag="reject", kw_only=True):
    label: str


Event = AnswerEvent | FactorEvent | RejectEvent
Status = Literal["open", "confirmed", "false_alarm"]


class Session(msgspec.Struct, kw_only=True):
    version: int = 1
    session: str
    vehicle: str
    status: Status = "open"
    t: float = 0.0
    characterisations: list[Characterisation]
    groundings: list[Grounding] = []
    ranking: Ranking
    events: list[Event] = []
    transcript: list[DialogTurn] = []
    operator_keys: list[str] = []  # what the operator already sent, so a resent message counts once
    backend: str = ""
    diagnosis: Diagnosis | None = None
    acked: bool = False
    case_id: str | None = None

    @property
    def is_open(self) -> bool:
        return self.status == "open"

    @property
    def answers(self) -> list[tuple[str, str]]:
        """(check, answer) of each check the operator answered, in turn."""
        return [(e.check, e.value) for e in self.events if isinstance(e, AnswerEvent)]

    @property
    def asked(self) -> list[str]:
        return [check for check, _ in self.answers]

    @property
    def rejected(self) -> set[str]:
        return {e.label for e in self.events if isinstance(e, RejectEvent)}

    @property
    def anomaly_ids(self) -> list[str]:
        return [c.anomaly.id for c in self.characterisations]


class SessionStore(Protocol):
    def save(self, session: Session) -> None: ...

    def load_all(self) -> list[Session]: ...


class RamSessionStore:
    """Sessions kept in memory only (tests and benches)."""

    def __init__(self) -> None:
        self.saved: dict[str, bytes] = {}

    def save(self, session: Session) -> None:
        self.saved[session.session] = msgspec.msgpack.encode(session)

    def load_all(self) -> list[Session]:
        return [msgspec.msgpack.decode(b, type=Session) for b in self.saved.values()]


# --- what a step sends out ------------------------------------------------------------------------------


@dataclass
class Outbox:
    turns: list[DialogTurn] = field(default_factory=list)
    diagnoses: list[Diagnosis] = field(default_factory=list)
    controls: list[Control] = field(default_factory=list)

    def __bool__(self) -> bool:
        return bool(self.turns or self.diagnoses or self.controls)


def belief_of(session: Session, taxonomy: Taxonomy, noise: float) -> dict[str, float]:
    """The belief now: the ranking, its leader held to MAX_PRIOR, with every operator event replayed over it."""
    belief = reasoning.held_below(session.ranking.belief)
    for event in session.events:
        if isinstance(event, AnswerEvent):
            check = taxonomy.checks.get(event.check)
            if check is not None and event.value in check.answers:
                belief = reasoning.update(belief, check, event.value, noise, taxonomy)
        elif isinstance(event, FactorEvent):
            belief = reasoning.normalise({k: p * event.factors.get(k, 1.0) for k, p in belief.items()})
        elif event.label in belief:
            belief[event.label] = 0.0
            if sum(belief.values()) <= 0.0:
                belief[UNKNOWN] = 1.0  # everything named was rejected: the cause is one we do not know
            belief = reasoning.normalise(belief)
    return belief


def answer_evidence(session: Session, taxonomy: Taxonomy, label: str) -> list[str]:
    """What the operator's answers and words say of ``label``: telling answers first, the latest first.

    An answer that only this kind of cause gives (its expected answer is not the normal one) tells the
    most; one that contradicts the cause next; a normal answer the cause also expects tells little.
    """
    ranked: list[tuple[int, int, str]] = []
    for order, event in enumerate(session.events):
        if isinstance(event, AnswerEvent) and event.check in taxonomy.checks and label != UNKNOWN:
            check = taxonomy.check(event.check)
            expected = check.expected_answer(label)
            if expected == event.value:
                weight = 0 if event.value != check.normal else 2
                verdict = "as this cause expects"
            else:
                weight, verdict = 1, f"this cause expects {expected}"
            ranked.append((weight, -order, f"operator: {event.check} = {event.value} ({verdict})"))
        elif isinstance(event, FactorEvent) and label in event.factors and event.factors[label] != 1.0:
            direction = "supports" if event.factors[label] > 1.0 else "weighs against"
            ranked.append((1, -order, f"operator's {event.kind} {direction} it"))
    return [note for _, _, note in sorted(ranked)]


class Dialogs:
    """Every dialog session of this agent, and the steps that move them on."""

    def __init__(self, taxonomy: Taxonomy, reasoner: Reasoner, search: Searcher, store: SessionStore, *,
                 noise: float = 0.1, knowledge_k: int = 3, max_queries: int = 4,
                 attach: Callable[[Characterisation, str], list[str]] | None = None,
                 join: JoinRule | None = None) -> None:
        self.taxonomy = taxonomy
        self.join = join or JoinRule()
        self.attach = attach  # files worth looking at for a new anomaly, e.g. its residual picture
        self.reasoner = reasoner
        self.search = search
        self.store = store
        self.noise = noise
        self.knowledge_k = knowledge_k
        self.max_queries = max_queries
        self.sessions: dict[str, Session] = {}
        self._seq: Iterator[int] = itertools.count(1)
        self._warn = Throttled(log)
        self.refusals = Refusals()
        for session in store.load_all():
            self.sessions[session.session] = settled(session)
            for label, description in self._learned(session).items():
                self.taxonomy = self.taxonomy.with_label(label, description)
            for c in session.characterisations:
                self._learn_from_cases(c)

    # --- queries over the state --------------------------------------------------------------------

    def open_sessions_for(self, vehicle: str) -> list[Session]:
        return sorted((s for s in self.sessions.values() if s.is_open and s.vehicle == vehicle), key=lambda s: s.t)

    def session_holding(self, anomaly_id: str, vehicle: str) -> Session | None:
        """The session (open or concluded) this anomaly already belongs to."""
        for session in self.sessions.values():
            if session.vehicle == vehicle and anomaly_id in session.anomaly_ids:
                return session
        return None

    def history(self, session: str | None = None, recent: int = RECENT_CONCLUDED) -> list[DialogTurn]:
        """One session's turns; or every open session's and the ``recent`` last concluded ones'."""
        if session is not None:
            chosen = [self.sessions[session]] if session in self.sessions else []
        else:
            ordered = sorted(self.sessions.values(), key=lambda s: s.t)
            concluded = {s.session for s in [s for s in ordered if not s.is_open][-recent:]} if recent > 0 else set()
            chosen = [s for s in ordered if s.is_open or s.session in concluded]
        return [turn for s in chosen for turn in s.transcript]

    def unacked(self) -> list[Diagnosis]:
        return [s.diagnosis for s in self.sessions.values() if s.diagnosis is not None and not s.acked]

    def belief(self, session: Session) -> dict[str, float]:
        return belief_of(session, self.taxonomy, self.noise)

    # --- steps ---------------------------------------------------------------------------------------

    def _learn_from_cases(self, c: Characterisation) -> None:
        """A cause the taxonomy lacks but a relevant past case carries (an operator taught it) becomes a
        candidate, so that the ranking can hold it and the operator can confirm it again by name."""
        self.taxonomy = label_models.with_learned(self.taxonomy, c.models)  # and the causes memory's cases taught
        for case in reasoning.relevant(c.retrieved):
            if case.label not in self.taxonomy.faults and case.label not in (UNKNOWN, "false_alarm"):
                self.taxonomy = self.taxonomy.with_label(
                    case.label, f"a cause an operator confirmed before (case {case.case_id})")

    def on_characterisation(self, c: Characterisation) -> Outbox:
        self._learn_from_cases(c)
        holding = self.session_holding(c.anomaly.id, c.vehicle)
        if holding is not None:
            # The same characterisation again (a republish, or a cache replayed to a restarted service).
            log.debug("anomaly %s is already in session %s", c.anomaly.id, holding.session)
            return Outbox()
        sid = session_id(c.vehicle, c.anomaly.id)
        if sid in self.sessions:
            log.info("anomaly %s: its session %s was concluded already", c.anomaly.id, sid)
            return Outbox()
        current, passed = session_to_join(self.open_sessions_for(c.vehicle), c, self.join, named=c.session)
        if current is not None:
            log.info("anomaly %s joins session %s", c.anomaly.id, current.session)
            return self._join(current, c)
        for why in passed:
            log.info("anomaly %s opens a session of its own: %s", c.anomaly.id, why)
        groundings, backend = self._ground(c, [c])
        rank, rank_backend = self.reasoner.rank([c], groundings, self.taxonomy)
        session = Session(session=sid, vehicle=c.vehicle, t=c.t, characterisations=[c], groundings=groundings,
                          ranking=rank, backend=_worst(backend, rank_backend))
        self.sessions[sid] = session
        opening = f"Anomaly {c.anomaly.id}: Agent A ({c.backend}) reports: {c.text}"
        return self._agent_turn(session, opening, self._attachments(c, sid), anomalies=[c.anomaly.id])

    def _join(self, session: Session, c: Characterisation) -> Outbox:
        session.characterisations.append(c)
        session.t = max(session.t, c.t)
        groundings, backend = self._ground(c, session.characterisations)
        session.groundings.extend(groundings)
        rank, rank_backend = self.reasoner.rank(session.characterisations, session.groundings, self.taxonomy)
        session.ranking = rank
        session.backend = _worst(backend, rank_backend)
        return self._agent_turn(session, f"New evidence joins this session: anomaly {c.anomaly.id}: {c.text}",
                                self._attachments(c, session.session), anomalies=[c.anomaly.id])

    def _attachments(self, c: Characterisation, sid: str) -> list[str]:
        if self.attach is None:
            return []
        try:
            return self.attach(c, sid)
        except Exception as exc:  # noqa: BLE001 - a picture is a nicety; the dialog goes on without it
            self._warn.warning("attach", "no picture for anomaly %s: %s", c.anomaly.id, exc)
            return []

    def _ground(self, c: Characterisation, all_cs: Sequence[Characterisation]) -> tuple[list[Grounding], str]:
        """Formulate the knowledge searches and run them: the agent's one tool."""
        preliminary = rules_prior(all_cs, [], self.taxonomy)
        queries, backend = self.reasoner.formulate(c, preliminary, self.taxonomy, self.max_queries)
        groundings = []
        for query in queries:
            try:
                hits = self.search(query.text, self.knowledge_k)
            except Exception as exc:  # noqa: BLE001 - a failed search leaves the dialog without that document
                self._warn.warning("search", "knowledge search failed (%s); ranking without it", exc)
                hits = []
            groundings.append(Grounding(query=query, hits=hits))
        return groundings, backend

    def on_operator(self, turn: DialogTurn, session_key: str | None = None) -> Outbox:
        sid = session_key or turn.session
        session = self.sessions.get(sid)
        if session is None:
            self._warn.warning("no-session", "operator message for unknown session %r ignored", sid)
            return self._refuse_closed(sid, turn.turn, self._no_session(sid), vehicle=turn.vehicle, t=turn.t)
        if turn.who != "operator":
            return Outbox()
        key = _operator_key(turn)
        if key in session.operator_keys:
            if session.is_open and session.operator_keys[-1] == key and session.transcript[-1].who == "operator":
                return self._reply(session, session.transcript[-1])  # recorded, then the agent stopped
            return Outbox()  # the client resent a message we already have
        if not session.is_open:
            self._warn.warning("closed", "operator message for concluded session %s ignored", sid)
            return self._refuse_closed(sid, turn.turn, f"session {sid} was concluded "
                                       f"({session.status.replace('_', ' ')}) before it arrived",
                                       vehicle=session.vehicle, t=session.t, session=session)
        session.operator_keys.append(key)
        session.t = max(session.t, turn.t)
        recorded = msgspec.structs.replace(turn, session=sid, turn=len(session.transcript), vehicle=session.vehicle,
                                           t=session.t)
        session.transcript.append(recorded)
        self.store.save(session)  # on disk before the (perhaps slow) reply: a crash now loses nothing said
        return self._reply(session, recorded)

    def refuse(self, session_key: str | None, data: bytes, error: str) -> Outbox:
        """An operator turn on ``session_key`` that could not be read, answered with why (aura.services.agent_b
        .refusals), so that its sender stops resending it."""
        sender = sender_of(data)
        sid = session_key or sender.session
        if not sid or sender.who == "agent":
            return Outbox()
        why = f"it could not be read ({error[:300]})"
        session = self.sessions.get(sid)
        vehicle = session.vehicle if session else (sender.vehicle or "rov1")[:200]
        if session is None:
            return self._refuse_closed(sid, sender.turn, f"{why}, and {self._no_session(sid)}", vehicle=vehicle, t=0.0)
        if not session.is_open:
            return self._refuse_closed(sid, sender.turn, f"{why}, and session {sid} is concluded", vehicle=vehicle,
                                       t=session.t, session=session)
        if not self.refusals.allow(sid, sender.turn, len(session.operator_keys)):  # until the operator moves on
            return Outbox()
        which = f"your turn {sender.turn}" if sender.turn is not None else "your last message"
        return self._agent_turn(session, f"I could not take {which}: {why}; please send it again.",
                                refused=sender.turn)

    def _no_session(self, sid: str) -> str:
        open_ids = [s.session for s in self.sessions.values() if s.is_open]
        return f"there is no session {sid!r} here (open: {', '.join(open_ids[-5:]) or 'none'})"

    def _refuse_closed(self, sid: str, refused: int | None, why: str, *, vehicle: str, t: float,
                       session: Session | None = None) -> Outbox:
        """A refusal for a session with no dialog to add it to (unknown or concluded): sent, not recorded."""
        state = len(session.transcript) if session else 0
        if len(sid) > 200 or not self.refusals.allow(sid, refused, state):
            return Outbox()
        number = max(state, (refused if refused is not None else -1) + 1)
        return Outbox(turns=[closed_reply(sid, number, refused, why, vehicle=vehicle, t=t)])

    def resume(self) -> Outbox:
        """After a restart: reply to what the operator said just before the agent stopped."""
        out = Outbox()
        for session in self.sessions.values():
            if session.is_open and session.transcript and session.transcript[-1].who == "operator":
                step = self._reply(session, session.transcript[-1])
                out.turns += step.turns
                out.diagnoses += step.diagnoses
                out.controls += step.controls
        return out

    def _reply(self, session: Session, turn: DialogTurn) -> Outbox:
        if turn.kind == "answer":
            return self._answer(session, turn)
        if turn.kind in ("context", "challenge"):
            kind: TextKind = "challenge" if turn.kind == "challenge" else "context"
            return self._free_text(session, turn.text, kind)
        if turn.kind == "reject":
            return self._reject(session, turn)
        if turn.kind == "confirm":
            return self._confirm(session, turn.confirm)
        return self._false_alarm(session)

    def _answer(self, session: Session, turn: DialogTurn) -> Outbox:
        answer = turn.answer
        assert answer is not None  # DialogTurn guarantees it for an answer
        check = self.taxonomy.checks.get(answer.check)
        if check is None:
            return self._agent_turn(session, f"I do not know the check {answer.check!r}; "
                                             f"catalogue checks are: {', '.join(self.taxonomy.checks)}.")
        if answer.value not in check.answers:
            return self._agent_turn(session, f"{check.id} answers are {', '.join(check.answers)}; "
                                             f"{answer.value!r} is not one of them.")
        session.events.append(AnswerEvent(check=check.id, value=answer.value))
        return self._agent_turn(session, f"Noted: {check.title.lower()} gives {answer.value}.")

    def _free_text(self, session: Session, text: str, kind: TextKind) -> Outbox:
        reading = self.reasoner.interpret(text, kind, self.belief(session), self.taxonomy)
        factors = {k: v for k, v in reading.factors.items() if k in self.taxonomy.faults or k == UNKNOWN}
        session.events.append(FactorEvent(kind=kind, factors=factors, note=reading.note))
        session.backend = reading.backend
        lead = "Your challenge is taken into account" if kind == "challenge" else "Thank you for the context"
        return self._agent_turn(session, f"{lead} ({reading.note}).")

    def _reject(self, session: Session, turn: DialogTurn) -> Outbox:
        belief = self.belief(session)
        named = turn.text.strip().lower()
        if turn.confirm is not None:
            named = turn.confirm.label
        elif turn.hypotheses:
            named = turn.hypotheses[0].label
        label = named if named in belief else max(belief, key=lambda k: belief[k])
        session.events.append(RejectEvent(label=label))
        return self._agent_turn(session, f"Dropped {label}.")

    def _confirm(self, session: Session, confirmation: Confirmation | None) -> Outbox:
        assert confirmation is not None  # DialogTurn guarantees it for a confirm
        label = confirmation.label
        if label not in self.taxonomy.faults and label != UNKNOWN and not confirmation.new:
            return self._agent_turn(session, f"{label!r} is not a known cause; name an existing one "
                                             f"({', '.join(self.taxonomy.labels)}) or confirm a new cause in "
                                             "your own words.")
        is_new = confirmation.new and label not in self.taxonomy.faults
        if is_new:
            self.taxonomy = self.taxonomy.with_label(label, confirmation.description or label)
        fault = self.taxonomy.faults.get(label)
        title = fault.title if fault else "unknown cause"
        description = confirmation.description or (fault.description if fault else None)
        root = RootCause(label=label, text=f"{title}: {description}" if description else title,
                         description=description, new=is_new)
        out = self._conclude(session, f"Confirmed by the operator: {title} ({label}). This case goes to memory.")
        session.status = "confirmed"
        session.diagnosis = self._diagnosis(session, root, false_alarm=False)
        out.diagnoses.append(session.diagnosis)
        self.store.save(session)
        return out

    def _false_alarm(self, session: Session) -> Outbox:
        out = self._conclude(session, "The operator calls a false alarm; the detector is told.")
        session.status = "false_alarm"
        for anomaly_id in session.anomaly_ids:
            out.controls.append(Control(vehicle=session.vehicle, t=session.t, seq=next(self._seq),
                                        command="false_alarm", anomaly_id=anomaly_id, by="agent_b"))
        session.diagnosis = self._diagnosis(session, None, false_alarm=True)
        out.diagnoses.append(session.diagnosis)
        self.store.save(session)
        return out

    def on_ack(self, ack: DiagnosisAck, session_key: str | None = None) -> bool:
        """True if this acknowledgement settles a diagnosis we were resending."""
        session = self.sessions.get(session_key or ack.session)
        if session is None or session.diagnosis is None or session.acked:
            return False
        if not ack.stored:
            self._warn.warning("ack-refused", "memory did not store session %s: %s", session.session, ack.error)
            return False
        session.acked = True
        session.case_id = ack.case_id
        self.store.save(session)
        self.sessions[session.session] = settled(session)  # never written again: its raw windows can go
        return True

    # --- building turns -----------------------------------------------------------------------------

    def hypotheses(self, session: Session) -> list[Hypothesis]:
        belief = self.belief(session)
        asked = session.asked
        ordered = sorted((k for k, p in belief.items() if p > 0.0), key=lambda k: (-belief[k], k))
        found = []
        for label in ordered[:MAX_HYPOTHESES]:
            # The most telling answer first, then what the data said, then the other answers.
            said = session.ranking.evidence.get(label, [])[: MAX_EVIDENCE - 2]
            answers = answer_evidence(session, self.taxonomy, label)[: MAX_EVIDENCE - len(said)]
            found.append(Hypothesis(label=label, probability=round(min(1.0, belief[label]), 6),
                                    evidence=[*answers[:1], *said, *answers[1:]],
                                    sources=list(dict.fromkeys(session.ranking.sources.get(label, []))),
                                    test=reasoning.confirming_check(label, self.taxonomy, asked)))
        return found

    def _agent_turn(self, session: Session, preface: str, attachments: Sequence[str] = (),
                    anomalies: Sequence[str] = (), refused: int | None = None) -> Outbox:
        belief = self.belief(session)
        check_id, _gain = reasoning.next_check(belief, self.taxonomy, self.noise, session.asked)
        models = [m for c in session.characterisations for m in c.models]
        shares = session.characterisations[-1].anomaly.contributions
        check_id = (taught_check(belief, self.taxonomy, models, session.asked, shares, catalogue=check_id,
                                 noise=self.noise)
                    or describing_check(session.ranking.belief, self.taxonomy, session.answers, shares,
                                        catalogue=check_id, cases=session.characterisations[-1].retrieved)
                    or check_id)
        latest = session.events[-1] if session.events else None
        if isinstance(latest, AnswerEvent) and unexplained((latest.check, latest.value), self.taxonomy):
            check_id = None  # a finding no catalogued cause gives: the leads go to the operator (unexplained.py)
        hyps = self.hypotheses(session)
        text = self._present(preface, hyps, check_id)
        turn = DialogTurn(vehicle=session.vehicle, t=session.t, seq=next(self._seq), session=session.session,
                          turn=len(session.transcript), who="agent",
                          kind="question" if check_id else "hypotheses", text=text, hypotheses=hyps,
                          check=check_id, backend=session.backend, attachments=list(attachments),
                          anomalies=list(anomalies), refused=refused)
        session.transcript.append(turn)
        self.store.save(session)
        return Outbox(turns=[turn])

    def _conclude(self, session: Session, text: str) -> Outbox:
        turn = DialogTurn(vehicle=session.vehicle, t=session.t, seq=next(self._seq), session=session.session,
                          turn=len(session.transcript), who="agent", kind="conclusion", text=text,
                          hypotheses=self.hypotheses(session), backend=session.backend)
        session.transcript.append(turn)
        return Outbox(turns=[turn])

    def _present(self, preface: str, hyps: Sequence[Hypothesis], check_id: str | None) -> str:
        parts = [preface]
        if hyps:
            lead = hyps[0]
            fault = self.taxonomy.faults.get(lead.label)
            name = fault.title if fault else "a cause the taxonomy does not know"
            parts.append(f"Leading hypothesis: {name} ({lead.label}), {lead.probability:.0%}.")
            if lead.evidence:
                parts.append("Evidence: " + "; ".join(lead.evidence[:3]) + ".")
            others = ", ".join(f"{h.label} {h.probability:.0%}" for h in hyps[1:4] if h.probability >= 0.005)
            if others:
                parts.append(f"Alternatives: {others}.")
            if lead.probability >= reasoning.CONFIDENT and lead.label != UNKNOWN:
                parts.append(f"If this matches what you see, confirm {lead.label}.")
            if lead.label == UNKNOWN:
                parts.append("None of the known causes fits well: if you found the cause, confirm it as a new "
                             "one in your own words.")
        if check_id:
            check = self.taxonomy.check(check_id)
            parts.append(f"Please check {check.id} ({check.title}): {check.ask} "
                         f"Answer with one of: {', '.join(check.answers)}.")
        else:
            parts.append("No catalogue check separates the remaining causes: tell me what you see, "
                         "or confirm a cause.")
        return " ".join(parts)

    # --- the diagnosis --------------------------------------------------------------------------------

    def _diagnosis(self, session: Session, root: RootCause | None, *, false_alarm: bool) -> Diagnosis:
        first = session.characterisations[0]
        summary = CharacterisationSummary(text=first.text, suspected=first.suspected, check=first.check,
                                          backend=first.backend)
        turns = sum(1 for t in session.transcript if t.who == "operator")
        return Diagnosis(vehicle=session.vehicle, t=session.t, seq=next(self._seq), session=session.session,
                         anomaly=first.anomaly, root_cause=root, turns=turns, first_characterisation=summary,
                         corrected_characterisation=self._lesson(session, root, false_alarm),
                         transcript=list(session.transcript), false_alarm=false_alarm)

    def _lesson(self, session: Session, root: RootCause | None, false_alarm: bool) -> str:
        """The characterisation Agent A should have given: the facts, then what they turned out to mean,
        how it was verified, and what the operator saw that the sensors could not."""
        anomaly = session.characterisations[0].anomaly
        facts = " ".join(reasoning.facts(anomaly, limit=3)) or session.characterisations[0].text
        mode = f"In {anomaly.mode}: " if anomaly.mode else ""
        if false_alarm or root is None:
            return f"{mode}{facts} The operator judged this normal running: a false alarm."
        checks = [f"{self.taxonomy.check(e.check).title.lower()} gave {e.value}" for e in session.events
                  if isinstance(e, AnswerEvent) and e.check in self.taxonomy.checks]
        verified = f" Verified: {'; '.join(checks)}." if checks else ""
        said = [t.text for t in session.transcript if t.who == "operator" and t.kind == "context" and t.text]
        context = "".join(f' The operator reported: "{_clip(text, LESSON_QUOTE).rstrip(".")}".' for text in said[-2:])
        cause = root.text.rstrip(". ")
        return f"{mode}{facts} Root cause confirmed by the operator: {cause} ({root.label}).{verified}{context}"

    @staticmethod
    def _learned(session: Session) -> Mapping[str, str]:
        d = session.diagnosis
        if d is not None and d.root_cause is not None and d.root_cause.new:
            return {d.root_cause.label: d.root_cause.description or d.root_cause.label}
        return {}


def _clip(text: str, limit: int) -> str:
    flat = " ".join(text.split())
    return flat if len(flat) <= limit else flat[: limit - 1] + "…"


def _operator_key(turn: DialogTurn) -> str:
    return msgspec.json.encode([turn.turn, turn.kind, turn.text, turn.answer, turn.confirm, turn.seq]).decode()


def _worst(*backends: str) -> str:
    """The label to show when steps used different backends: a fallback is worth saying."""
    for backend in backends:
        if "fallback" in backend:
            return backend
    return backends[-1] if backends else ""


def answer_turn(session: str, check: str, value: str, *, turn: int = 0, t: float = 0.0) -> DialogTurn:
    """An operator's answer to a check (for tests, benches and the client)."""
    return DialogTurn(session=session, turn=turn, t=t, who="operator", kind="answer",
                      answer=CheckAnswer(check=check, value=value), text=f"{check} = {value}")
