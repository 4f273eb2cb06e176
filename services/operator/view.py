"""What the operator sees: rich renderables of each turn and of the sessions (pure, no bus)."""

from rich.console import Group, RenderableType
from rich.markup import escape
from rich.panel import Panel
from rich.table import Table
from rich.text import Text

from aura.common.schemas import DialogTurn
from aura.common.sessions import Sessions
from aura.common.taxonomy import Taxonomy
from aura.common.text import printable
from aura.common.words import turn_label


def cell(text: object) -> str:
    """Bus text for a place rich reads as markup (a table cell, a title): escapes shown, markup inert."""
    return escape(printable(text, newlines=False))

DETAILED = 3  # hypotheses shown with their evidence; the rest by name and probability only


def hypotheses_table(turn: DialogTurn) -> Table:
    table = Table("#", "cause", "p", "evidence", "sources", "test", expand=True, show_lines=True)
    for n, h in enumerate(turn.hypotheses, start=1):
        detailed = n <= DETAILED
        table.add_row(str(n), cell(h.label), f"{h.probability:.0%}",
                      "\n".join(f"• {cell(e)}" for e in h.evidence[:4]) if detailed else "",
                      "\n".join(cell(x) for x in h.sources[:4]) if detailed else "", cell(h.test or ""))
    return table


def render_turn(turn: DialogTurn, taxonomy: Taxonomy) -> RenderableType:
    if turn.who == "operator":
        return Text.assemble(("  you ", "bold cyan"), (f"[{turn_label(turn.who, turn.turn, turn.kind)}] ", "cyan"),
                             printable(turn.text))
    parts: list[RenderableType] = [Text(printable(turn.text))]
    if turn.hypotheses:
        parts.append(hypotheses_table(turn))
    if turn.check and turn.check in taxonomy.checks:
        check = taxonomy.check(turn.check)
        parts.append(Text.assemble(("Check asked: ", "bold yellow"), f"{check.id} ({check.title}) — answer with ",
                                   (" | ".join(check.answers), "yellow")))
    for path in turn.attachments:
        parts.append(Text.assemble(("Picture: ", "bold"), printable(path, newlines=False)))
    style = "green" if turn.kind == "conclusion" else "blue"
    title = f"{cell(turn.session)} · {turn_label(turn.who, turn.turn, turn.kind)}"
    return Panel(Group(*parts), title=title, subtitle=cell(turn.backend or ""), border_style=style)


def sessions_table(sessions: Sessions, current: str | None) -> Table:
    table = Table("n", "session", "state", "replies", "leading cause", "asked")  # replies: as a diagnosis counts turns
    for n, sid in enumerate(sessions.ids(), start=1):
        last = sessions.last_agent(sid)
        lead = f"{cell(last.hypotheses[0].label)} {last.hypotheses[0].probability:.0%}" if last and last.hypotheses \
            else ""
        marker = "*" if sid == current else ""
        table.add_row(f"{n}{marker}", cell(sid), "open" if sessions.is_open(sid) else "concluded",
                      str(sum(t.who == "operator" for t in sessions.ordered(sid))), lead,
                      cell(last.check or "") if last else "")
    return table


HELP = """answer [CHECK] VALUE · VALUE · context TEXT · challenge TEXT · confirm LABEL · confirm new "CAUSE" ·
reject [LABEL] · false alarm · nominal on|off · sessions · use ID|N · show · help · quit"""
