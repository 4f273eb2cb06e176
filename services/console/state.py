"""What the console shows, as the bus tells it: anomalies, Agent A's characterisations, the dialog sessions, the
diagnoses memory stored, and who is up. Pure: no Zenoh, no HTTP; the page is drawn from this by `view`.

Every page shows the same state, and so does `aura operator`: nothing here comes from a page but the notices of
what it sent. The page's items are the sessions (``s:<session>``) and the anomalies no session holds yet
(``a:<anomaly id>``); each item carries the revision at which it last changed, so a page is sent only what did.
"""

from collections import OrderedDict

from aura.common.keys import session_id
from aura.common.schemas import Anomaly, Characterisation, Diagnosis, DiagnosisAck, DialogTurn
from aura.common.sessions import Sessions
from aura.common.taxonomy import Taxonomy


def session_item(session: str) -> str:
    return f"s:{session}"


def anomaly_item(anomaly_id: str) -> str:
    return f"a:{anomaly_id}"


class ConsoleState:
    def __init__(self, taxonomy: Taxonomy, keep: int = 200) -> None:
        self.taxonomy = taxonomy
        self.keep = keep
        self.sessions = Sessions()
        self.anomalies: OrderedDict[str, Anomaly] = OrderedDict()
        self.characterisations: dict[str, Characterisation] = {}  # by anomaly id
        self.session_of: dict[str, str] = {}  # anomaly id -> the session it is in
        self.awaited: dict[str, str] = {}  # anomaly id -> the session it should open or join, not seen yet
        self.diagnoses: dict[str, Diagnosis] = {}
        self.acks: dict[str, DiagnosisAck] = {}
        self.up: set[str] = set()
        self.notices: dict[str, str] = {}  # item -> one line for the pilot (what was sent, what went wrong)
        self.revision = 0
        self.changed_at: dict[str, int] = {}  # item -> the revision it last changed at
        self.news_at: dict[str, int] = {}  # item -> the revision of its last anomaly or opening: what is live

    # --- what changed ----------------------------------------------------------------------------------

    def _touch(self, item: str, news: bool = False) -> None:
        self.revision += 1
        self.changed_at[item] = self.revision
        if news or item not in self.news_at:
            self.news_at[item] = self.revision

    def _touch_all(self) -> None:
        self.revision += 1

    def item_of(self, anomaly_id: str) -> str:
        session = self.session_of.get(anomaly_id)
        return session_item(session) if session else anomaly_item(anomaly_id)

    def items(self) -> list[str]:
        """Every item, the newest news first."""
        live = [session_item(s) for s in self.sessions.ids()]
        live += [anomaly_item(a) for a in self.anomalies if a not in self.session_of]
        return sorted(live, key=lambda item: self.news_at.get(item, 0), reverse=True)

    def live(self) -> str | None:
        """The item a page that follows the news shows: the newest anomaly's, or the newest session's."""
        items = self.items()
        return items[0] if items else None

    # --- from the bus ----------------------------------------------------------------------------------

    def on_anomaly(self, anomaly: Anomaly) -> bool:
        if anomaly.id in self.anomalies:
            return False
        self.anomalies[anomaly.id] = anomaly
        while len(self.anomalies) > self.keep:
            old, _ = self.anomalies.popitem(last=False)
            self.characterisations.pop(old, None)
            self.awaited.pop(old, None)
            if old not in self.session_of:
                self.changed_at.pop(anomaly_item(old), None)
                self.news_at.pop(anomaly_item(old), None)
        sid = session_id(anomaly.vehicle, anomaly.id)
        if self.sessions.ordered(sid):
            self.session_of[anomaly.id] = sid  # agent_b's turn came first
        self._touch(self.item_of(anomaly.id), news=True)
        return True

    def on_characterisation(self, c: Characterisation) -> bool:
        aid = c.anomaly.id
        if aid in self.characterisations:
            return False
        self.on_anomaly(c.anomaly)  # a console that missed the anomaly itself
        self.characterisations[aid] = c
        if aid not in self.session_of:
            target = self._session_for(c)
            if self.sessions.ordered(target):
                self._join(aid, target)
            else:
                self.awaited[aid] = target
        self._touch(self.item_of(aid), news=True)
        return True

    def _session_for(self, c: Characterisation) -> str:
        """The session agent_b puts this anomaly in: the one Agent A saw open, else the vehicle's open one, else
        a new one of its own."""
        if c.session and self.sessions.is_open(c.session):
            return c.session
        open_here = [s for s in self.sessions.open_ids() if self.vehicle_of(s) == c.vehicle]
        return open_here[-1] if open_here else session_id(c.vehicle, c.anomaly.id)

    def vehicle_of(self, session: str) -> str | None:
        turns = self.sessions.ordered(session)
        return turns[0].vehicle if turns else None

    def _join(self, anomaly_id: str, session: str) -> None:
        was = self.item_of(anomaly_id)
        self.session_of[anomaly_id] = session
        self.awaited.pop(anomaly_id, None)
        if was != session_item(session):
            self.changed_at.pop(was, None)
            self.news_at.pop(was, None)
            self.notices.pop(was, None)

    def on_turn(self, turn: DialogTurn) -> bool:
        first = not self.sessions.ordered(turn.session)
        if not self.sessions.add(turn):
            return False
        item = session_item(turn.session)
        if first:
            for aid, anomaly in self.anomalies.items():
                opens = session_id(anomaly.vehicle, aid) == turn.session
                if aid not in self.session_of and (opens or self.awaited.get(aid) == turn.session):
                    self._join(aid, turn.session)
        if turn.who == "agent":
            self.notices.pop(item, None)
        self._touch(item, news=first)
        return True

    def on_diagnosis(self, diagnosis: Diagnosis) -> bool:
        old = self.diagnoses.get(diagnosis.session)
        if old is not None and old.seq == diagnosis.seq:
            return False  # agent_b sends it again until memory acknowledges it
        self.diagnoses[diagnosis.session] = diagnosis
        if diagnosis.anomaly.id not in self.anomalies:
            self.on_anomaly(diagnosis.anomaly)
        if diagnosis.anomaly.id not in self.session_of:
            self._join(diagnosis.anomaly.id, diagnosis.session)
        self._touch(session_item(diagnosis.session))
        return True

    def on_ack(self, ack: DiagnosisAck, session: str) -> bool:
        old = self.acks.get(session)
        if old is not None and (old.stored, old.case_id, old.error) == (ack.stored, ack.case_id, ack.error):
            return False
        self.acks[session] = ack
        self._touch(session_item(session))
        return True

    def on_health(self, service: str, up: bool) -> bool:
        if (service in self.up) == up:
            return False
        if up:
            self.up.add(service)
        else:
            self.up.discard(service)
        self._touch_all()
        return True

    # --- from a page -----------------------------------------------------------------------------------

    def notice(self, item: str, text: str) -> None:
        self.notices[item] = text
        self._touch(item)
