"""What the operator sees: the sessions as they came in, and rich renderables of each turn (pure, no bus)."""

from rich.console import Group, RenderableType
from rich.panel import Panel
from rich.table import Table
from rich.text import Text

from aura.common.schemas import DialogTurn
from aura.common.taxonomy import Taxonomy
from aura.common.words import turn_label


class Sessions:
    """Every turn seen, from live samples or a history query, once each and in order."""

    def __init__(self) -> None:
        self._turns: dict[str, dict[tuple[str, int], DialogTurn]] = {}

    def add(self, turn: DialogTurn) -> bool:
        """True if the turn is new to us."""
        turns = self._turns.setdefault(turn.session, {})
        key = (turn.who, turn.turn)
        if key in turns:
            return False
        turns[key] = turn
        return True

    def ids(self) -> list[str]:
        return sorted(self._turns, key=lambda s: min((t.t for t in self._turns[s].values()), default=0.0))

    def ordered(self, session: str) -> list[DialogTurn]:
        return sorted(self._turns.get(session, {}).values(), key=lambda t: (t.turn, t.who != "agent"))

    def last_agent(self, session: str) -> DialogTurn | None:
        agent = [t for t in self.ordered(session) if t.who == "agent"]
        return agent[-1] if agent else None

    def is_open(self, session: str) -> bool:
        last = self.last_agent(session)
        return last is not None and last.kind != "conclusion"

    def open_ids(self) -> list[str]:
        return [s for s in self.ids() if self.is_open(s)]

    def next_turn(self, session: str) -> int:
        return max((t.turn for t in self.ordered(session)), default=-1) + 1

    def vehicle_time(self, session: str) -> float:
        return max((t.t for t in self.ordered(session)), default=0.0)


DETAILED = 3  # hypotheses shown with their evidence; the rest by name and probability only


def hypotheses_table(turn: DialogTurn) -> Table:
    table = Table("#", "cause", "p", "evidence", "sources", "test", expand=True, show_lines=True)
    for n, h in enumerate(turn.hypotheses, start=1):
        detailed = n <= DETAILED
        table.add_row(str(n), h.label, f"{h.probability:.0%}",
                      "\n".join(f"• {e}" for e in h.evidence[:4]) if detailed else "",
                      "\n".join(h.sources[:4]) if detailed else "", h.test or "")
    return table


def render_turn(turn: DialogTurn, taxonomy: Taxonomy) -> RenderableType:
    if turn.who == "operator":
        return Text.assemble(("  you ", "bold cyan"), (f"[{turn_label(turn.who, turn.turn, turn.kind)}] ", "cyan"),
                             turn.text)
    parts: list[RenderableType] = [Text(turn.text)]
    if turn.hypotheses:
        parts.append(hypotheses_table(turn))
    if turn.check and turn.check in taxonomy.checks:
        check = taxonomy.check(turn.check)
        parts.append(Text.assemble(("Check asked: ", "bold yellow"), f"{check.id} ({check.title}) — answer with ",
                                   (" | ".join(check.answers), "yellow")))
    for path in turn.attachments:
        parts.append(Text.assemble(("Picture: ", "bold"), path))
    style = "green" if turn.kind == "conclusion" else "blue"
    title = f"{turn.session} · {turn_label(turn.who, turn.turn, turn.kind)}"
    return Panel(Group(*parts), title=title, subtitle=turn.backend or "", border_style=style)


def sessions_table(sessions: Sessions, current: str | None) -> Table:
    table = Table("n", "session", "state", "replies", "leading cause", "asked")  # replies: as a diagnosis counts turns
    for n, sid in enumerate(sessions.ids(), start=1):
        last = sessions.last_agent(sid)
        lead = f"{last.hypotheses[0].label} {last.hypotheses[0].probability:.0%}" if last and last.hypotheses else ""
        marker = "*" if sid == current else ""
        table.add_row(f"{n}{marker}", sid, "open" if sessions.is_open(sid) else "concluded",
                      str(sum(t.who == "operator" for t in sessions.ordered(sid))), lead,
                      (last.check or "") if last else "")
    return table


HELP = """answer [CHECK] VALUE · VALUE · context TEXT · challenge TEXT · confirm LABEL · confirm new "CAUSE" ·
reject [LABEL] · false alarm · nominal on|off · sessions · use ID|N · show · help · quit"""
