"""`aura operator` on the bus: the dialog sessions in, the operator's replies and nominal marks out.

The client owns nothing: it reads ``<root>/dialog/**``, asks agent_b for the history of sessions that
opened before it started, and publishes on ``<root>/dialog/<session>/operator`` and
``<root>/detector/control``. A message is sent again until the agent answers it (the agent counts a
repeated message once), so a message is not lost to a peer that is still connecting.
"""

import itertools
import logging
import math
import queue
import threading
import time
from collections.abc import Callable, Iterator

import zenoh
from rich.console import Console
from rich.markup import escape

from aura.common.bus import Bus, Inbox
from aura.common.commands import Command, Local, Nominal, Problem, Say, parse, to_control, to_turn
from aura.common.logs import Throttled
from aura.common.schemas import DialogTurn, Envelope, PayloadError, decode
from aura.common.sessions import Sessions, Unanswered, answered
from aura.common.taxonomy import Taxonomy
from aura.common.text import printable
from aura.services.operator.view import HELP, cell, render_turn, sessions_table

log = logging.getLogger("aura.operator")


def _matching(publisher: zenoh.Publisher) -> bool:
    status = publisher.matching_status
    return bool(getattr(status, "matching", status))


class OperatorClient:
    def __init__(self, bus: Bus, taxonomy: Taxonomy, console: Console) -> None:
        self.bus = bus
        self.keys = bus.keys
        self.taxonomy = taxonomy
        self.console = console
        self.sessions = Sessions()
        self.current: str | None = None
        self.pending = Unanswered()  # sent, not answered yet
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
        """Publish once a subscriber is known to match (a fresh peer's first put would go nowhere), on the bus's
        event publisher like every other event: reliable, blocking, and cached for a subscriber that comes back
        while this client runs. The plain publisher only asks Zenoh whether anyone listens; it never puts."""
        with self.bus.session.declare_publisher(key) as probe:
            deadline = time.monotonic() + wait
            while not _matching(probe) and time.monotonic() < deadline:
                time.sleep(0.02)
            self.bus.put(key, payload)
            return _matching(probe)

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
        return answered(self.sessions, sent)

    def send_and_wait(self, session: str, say: Say, wait: float | None = None, *, every: float = 1.0,
                      on_turn: Callable[[DialogTurn], None] | None = None,
                      stop: threading.Event | None = None) -> DialogTurn | None:
        """Send, and send again every ``every`` s until the agent answers, ``stop`` is set or ``wait`` s pass (by
        default never: a turn is not given up because agent_b is down a while)."""
        sent = self.say(session, say)
        deadline = math.inf if wait is None else time.monotonic() + wait
        next_send = time.monotonic() + every
        while time.monotonic() < deadline and not (stop is not None and stop.is_set()):
            for turn in self.poll(timeout=0.1):
                if on_turn:
                    on_turn(turn)
            if self.answered(sent):
                return self.sessions.last_agent(session)
            if time.monotonic() >= next_send:
                self.resend(sent)
                next_send = time.monotonic() + every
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
        return self.sessions.learned_labels(self.taxonomy.labels)

    def execute(self, command: Command) -> bool:
        """Carry out one command; False when the operator quits."""
        if isinstance(command, Problem):
            self.console.print(f"[red]{escape(printable(command.message))}[/red]")
        elif isinstance(command, Nominal):
            self.nominal(command.on)
            self.console.print(f"[green]told the detector: nominal {'on' if command.on else 'off'}[/green]")
        elif isinstance(command, Local):
            return self._local(command)
        elif self.current is None:
            self.console.print("[red]no session selected: 'sessions', then 'use N'[/red]")
        else:
            try:
                turn = self.say(self.current, command)
            except ValueError as exc:  # what agent_b would refuse (a PayloadError among them): said here, not sent
                self.console.print(f"[red]not sent: {escape(printable(exc))}[/red]")
                return True
            self.pending.add(turn, time.monotonic())
        return True

    def keep_sending(self, now: float) -> None:
        """Send again what the agent has not answered yet, until it does (or its session closes); when it is
        slow, say so once."""
        resend, slow = self.pending.due(self.sessions, now)
        for turn in slow:
            self.console.print(f"[yellow]agent_b has not answered your {turn.kind} in {self.pending.slow:g} s: "
                               "still sending it ('sessions' to check who is up)[/yellow]")
        for turn in resend:
            self.resend(turn)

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
                self.console.print(f"[red]no session {cell(repr(command.arg))}[/red]")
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
                    self.console.print(f"[bold]new session {cell(turn.session)}[/bold]: 'use {cell(turn.session)}'")
            self.keep_sending(time.monotonic())
            try:
                line = lines.get_nowait()
            except queue.Empty:
                continue
            command = None if line is None else parse(line, self.taxonomy, self.asked(), self.learned_labels())
            if command is None or not self.execute(command):
                self.drain(wait=10.0)
                return
