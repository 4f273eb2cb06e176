"""Bus text shown to a person: every control, escape and hiding character visible, never obeyed."""

import io
import json
import logging

from rich.console import Console

from aura.common.schemas import DialogTurn, Hypothesis
from aura.common.taxonomy import load_taxonomy
from aura.common.text import json_printable, printable

# Clear screen and home, a cursor move, a window title, the clipboard (OSC 52), a CSI in its 8-bit form, a
# carriage return that overwrites, a right-to-left override, a bell.
NASTY = ("\x1b[2J\x1b[H" "\x1b[10;10H" "\x1b]0;pwned\x07" "\x1b]52;c;cm0gLXJmIH4=\x07" "\x9b31m" "ok\rEVIL"
         "\u202etxt.exe" "\x07")


def _obeyable(s: str) -> list[str]:
    return [c for c in s if (ord(c) < 0x20 and c not in "\n\t") or 0x7f <= ord(c) <= 0x9f or c in "\u202e\u2066"]


def test_printable_shows_every_escape_and_keeps_the_words() -> None:
    shown = printable(NASTY)
    assert _obeyable(shown) == []
    assert "\\x1b[2J" in shown and "\\x1b]52;c;" in shown and "\\x9b" in shown and "\\u202e" in shown
    assert "ok\\x0dEVIL" in shown and "pwned" in shown
    assert printable("two\nlines\tand a tab") == "two\nlines\tand a tab"
    assert printable("two\nlines", newlines=False) == "two\\x0alines"
    assert printable("é ü 日本 ✓") == "é ü 日本 ✓"  # the rest of Unicode is text
    assert printable("x" * 50, limit=10) == "x" * 10 + "… (40 more characters)"


def test_json_printable_stays_json() -> None:
    text = json_printable(json.dumps({"lesson": NASTY}, ensure_ascii=False))
    assert _obeyable(text) == []
    assert json.loads(text) == {"lesson": NASTY}


def test_the_operator_terminal_gets_no_escape_sequence() -> None:
    from aura.services.operator.view import Sessions, render_turn, sessions_table

    turn = DialogTurn(session=f"s1{NASTY}[red]x", turn=0, who="agent", kind="hypotheses", text=NASTY,
                      hypotheses=[Hypothesis(label="tether_snag", probability=0.5, evidence=[NASTY], sources=[NASTY])],
                      backend=NASTY, attachments=[NASTY])
    out = io.StringIO()
    console = Console(file=out, force_terminal=False, width=200, color_system=None)
    console.print(render_turn(turn, load_taxonomy()))
    console.print(render_turn(DialogTurn(session="s1", turn=1, who="operator", kind="context", text=NASTY),
                              load_taxonomy()))
    sessions = Sessions()
    sessions.add(turn)
    console.print(sessions_table(sessions, None))
    text = out.getvalue()
    assert _obeyable(text) == []
    assert "\\x1b]52;c;" in text and "[red]x" in text  # shown as typed, markup inert


def test_log_lines_quote_bus_text_without_obeying_it() -> None:
    from aura.common.logs import FORMAT, PrintableFormatter

    stream = io.StringIO()
    handler = logging.StreamHandler(stream)
    handler.setFormatter(PrintableFormatter(FORMAT))
    log = logging.getLogger("test.text.printable")
    log.addHandler(handler)
    try:
        log.warning("vehicle says: %s", NASTY)
    finally:
        log.removeHandler(handler)
    assert _obeyable(stream.getvalue().rstrip("\n")) == []
    assert "\\x1b]0;pwned" in stream.getvalue()
