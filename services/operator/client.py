"""`aura operator` on the bus: the dialog sessions in, the operator's replies and nominal marks out.

The client owns nothing: it reads ``<root>/dialog/**``, asks agent_b for the history of sessions that
opened before it started, and publishes on ``<root>/dialog/<session>/operator`` and
``<root>/detector/control``. A message is sent again until the agent answers it (the agent counts a
repeated message once), so a message is not lost to a peer that is still connecting.
"""

import itertools
import logging
import queue
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import zenoh
from rich.console import Console

from aura.common.backoff import Backoff, Retries
from aura.common.bus import Bus, Inbox
from aura.common.logs import Throttled
from aura.common.schemas import DialogTurn, Envelope, PayloadError, decode, encode
from aura.common.taxonomy import Taxonomy
from aura.services.operator.commands import Command, Local, Nominal, Problem, Say, parse, to_control, to_turn
from aura.services.operator.view import HELP, Sessions, render_turn, sessions_table

log = logging.getLogger("aura.operator")


def _matching(publisher: zenoh.Publisher) -> bool:
    status = publisher.matching_status
    return bool(getattr(status, "matching", status))


RESEND_S = 2.0  # a reply the agent has not answered is sent again this often


@dataclass
class Pending:
    turn: DialogTurn
    since: float


class OperatorClient:
    def __init__(self, bus: Bus, taxonomy: Taxonomy, console: Console) -> None:
        self.bus = bus
        self.keys = bus.keys
        self.taxonomy = taxonomy
        self.console = console
        self.sessions = Sessions()
        self.current: str | None = None
        self.pending: list[Pending] = []  # sent, not answered yet
        self.resends: Retries[tuple[str, int]] = Retries(Backoff(RESEND_S, factor=1.0))  # (session, turn)
        self.inbox = Inbox()
        self._seq: Iterator[int] = itertools.count(int(time.time() * 1000) % 1_000_000_000)
        self._warn = Throttled(log)
        bus.subscribe(self.keys.dialog_all, self.inbox, tag="dialog")

    # --- in --------------------------------------------------------------------------------------------

    def fetch_history(self, session: str | None = None, timeout: float = 2.0) -> list[DialogTurn]:
        """Every turn agent_b holds (of one session, or all), added to what we show; the new ones returned."""
        key = self.keys.dialog_history(session) if session else self.keys.dialog_history_all
        new = []
        for answer in self.bus.session.get(key, timeout=timeout, consolidation=zenoh.ConsolidationMode.NONE):
            if answer.ok is None:
                continue
            turn = self._decode(answer.ok.payload.to_bytes())
            if turn is not None and self.sessions.add(turn):
                new.append(turn)
        return sorted(new, key=lambda t: (t.session, t.turn))

    def poll(self, timeout: float = 0.0) -> list[DialogTurn]:
        """Turns that arrived live since the last call."""
        new = []
        message = self.inbox.get(timeout=timeout)
        while message is not None:
            if not message.key.endswith("/history"):
                turn = self._decode(message.payload)
                if turn is not None and self.sessions.add(turn):
                    new.append(turn)
            message = self.inbox.get(timeout=0)
        return new

    def _decode(self, data: bytes) -> DialogTurn | None:
        try:
            return decode(data, DialogTurn)
        except PayloadError as exc:
            self._warn.warning("bad", "ignored a dialog payload: %s", exc)
            return None

    # --- out -------------------------------------------------------------------------------------------

    def say(self, session: str, say: Say) -> DialogTurn:
        turn = to_turn(say, session, turn=self.sessions.next_turn(session), t=self.sessions.vehicle_time(session),
                       seq=next(self._seq), vehicle=self.bus.vehicle)
        self.bus.put(self.keys.dialog_operator(session), turn)
        return turn

    def resend(self, turn: DialogTurn) -> None:
        self.bus.put(self.keys.dialog_operator(turn.session), turn)

    def put_when_heard(self, key: str, payload: Envelope, wait: float) -> bool:
        """Publish once a subscriber is known to match (a fresh peer's first put would go nowhere)."""
        with self.bus.session.declare_publisher(key) as publisher:
            deadline = time.monotonic() + wait
            while not _matching(publisher) and time.monotonic() < deadline:
                time.sleep(0.02)
            publisher.put(encode(payload))
            return _matching(publisher)

    def nominal(self, on: bool, wait: float = 0.0) -> bool:
        """Tell the detector; with ``wait``, first wait up to that long for it to be listening."""
        session = self.current
        t = self.sessions.vehicle_time(session) if session else 0.0
        control = to_control(Nominal(on), t=t, seq=next(self._seq), vehicle=self.bus.vehicle)
        if wait > 0.0:
            return self.put_when_heard(self.keys.detector_control, control, wait)
        self.bus.put(self.keys.detector_control, control)
        return True

    def answered(self, sent: DialogTurn) -> bool:
        last = self.sessions.last_agent(sent.session)
        return last is not None and last.turn > sent.turn

    def send_and_wait(self, session: str, say: Say, wait: float, every: float = 1.0,
                      on_turn: Callable[[DialogTurn], None] | None = None) -> DialogTurn | None:
        """Send, and send again every ``every`` s until the agent answers or ``wait`` s pass."""
        sent = self.say(session, say)
        start = time.monotonic()
        deadline = start + wait
        again: Retries[int] = Retries(Backoff(every, factor=1.0))
        again.add(sent.turn, start, first_at=start + every)
        while time.monotonic() < deadline:
            for turn in self.poll(timeout=0.1):
                if on_turn:
                    on_turn(turn)
            if self.answered(sent):
                return self.sessions.last_agent(session)
            if again.due(time.monotonic()):
                self.resend(sent)
        return None

    # --- the interactive client --------------------------------------------------------------------------

    def show(self, session: str) -> None:
        for turn in self.sessions.ordered(session):
            self.console.print(render_turn(turn, self.taxonomy))

    def choose(self, arg: str) -> str | None:
        ids = self.sessions.ids()
        if arg.isdigit() and 1 <= int(arg) <= len(ids):
            return ids[int(arg) - 1]
        return arg if arg in ids else None

    def asked(self) -> str | None:
        last = self.sessions.last_agent(self.current) if self.current else None
        return last.check if last else None

    def learned_labels(self) -> tuple[str, ...]:
        labels = {h.label for s in self.sessions.ids() for t in self.sessions.ordered(s) for h in t.hypotheses}
        return tuple(sorted(labels - set(self.taxonomy.labels)))

    def execute(self, command: Command) -> bool:
        """Carry out one command; False when the operator quits."""
        if isinstance(command, Problem):
            self.console.print(f"[red]{command.message}[/red]")
        elif isinstance(command, Nominal):
            self.nominal(command.on)
            self.console.print(f"[green]told the detector: nominal {'on' if command.on else 'off'}[/green]")
        elif isinstance(command, Local):
            return self._local(command)
        elif self.current is None:
            self.console.print("[red]no session selected: 'sessions', then 'use N'[/red]")
        else:
            now = time.monotonic()
            turn = self.say(self.current, command)
            self.pending.append(Pending(turn, since=now))
            self.resends.add((turn.session, turn.turn), now, first_at=now + RESEND_S)
        return True

    def keep_sending(self, now: float, give_up: float = 60.0) -> None:
        """Send again, every RESEND_S, what the agent has not answered yet; after ``give_up`` s say so and stop."""
        still = []
        for item in self.pending:
            key = (item.turn.session, item.turn.turn)
            if self.answered(item.turn) or not self.sessions.is_open(item.turn.session):
                self.resends.done(key)
                continue
            if now - item.since > give_up:
                self.console.print(f"[red]agent_b did not answer your {item.turn.kind} in {give_up:g} s: "
                                   "is it up? ('sessions' to check, then reply again)[/red]")
                self.resends.done(key)
                continue
            still.append(item)
        self.pending = still
        by_key = {(item.turn.session, item.turn.turn): item.turn for item in still}
        for key in self.resends.due(now):
            self.resend(by_key[key])

    def drain(self, wait: float) -> None:
        """Before quitting: wait up to ``wait`` s for the agent to answer what was sent."""
        deadline = time.monotonic() + wait
        while self.pending and time.monotonic() < deadline:
            for turn in self.poll(timeout=0.1):
                if turn.session == self.current:
                    self.console.print(render_turn(turn, self.taxonomy))
            self.keep_sending(time.monotonic())

    def _local(self, command: Local) -> bool:
        if command.what == "quit":
            return False
        if command.what == "help":
            self.console.print(HELP)
        elif command.what == "sessions":
            self.console.print(sessions_table(self.sessions, self.current))
        elif command.what == "use":
            chosen = self.choose(command.arg)
            if chosen is None:
                self.console.print(f"[red]no session {command.arg!r}[/red]")
            else:
                self.current = chosen
                self.show(chosen)
        elif self.current:
            self.show(self.current)
        return True

    def interactive(self, stop: threading.Event) -> None:
        lines: queue.Queue[str | None] = queue.Queue()

        def read() -> None:
            while not stop.is_set():
                try:
                    lines.put(input("you> "))
                except (EOFError, KeyboardInterrupt):
                    lines.put(None)
                    return

        self.fetch_history()
        open_ids = self.sessions.open_ids()
        self.current = open_ids[-1] if open_ids else None
        self.console.print(sessions_table(self.sessions, self.current))
        if self.current:
            self.show(self.current)
        if "agent_b" not in self.bus.alive(timeout=1.0):
            self.console.print("[yellow]agent_b is not up: replies wait until it is[/yellow]")
        self.console.print(f"[dim]{HELP}[/dim]")
        threading.Thread(target=read, name="operator-input", daemon=True).start()
        while not stop.is_set():
            for turn in self.poll(timeout=0.1):
                if self.current is None and turn.who == "agent":
                    self.current = turn.session
                if turn.session == self.current:
                    self.console.print(render_turn(turn, self.taxonomy))
                elif turn.who == "agent" and turn.turn == 0:
                    self.console.print(f"[bold]new session {turn.session}[/bold]: 'use {turn.session}'")
            self.keep_sending(time.monotonic())
            try:
                line = lines.get_nowait()
            except queue.Empty:
                continue
            command = None if line is None else parse(line, self.taxonomy, self.asked(), self.learned_labels())
            if command is None or not self.execute(command):
                self.drain(wait=10.0)
                return
