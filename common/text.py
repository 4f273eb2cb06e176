"""Text from the bus made safe to show a person: on a terminal, in a log, on a web page.

Anything on the bus may come from a broken or hostile peer, and a terminal obeys what it prints: ESC and CSI
sequences clear the screen, move the cursor, set the window title, or (OSC 52) write the clipboard; a carriage
return or backspace overwrites what was shown; bidirectional overrides make text read differently from what
it is. `printable` shows every such character as a visible escape (``\\x1b``, ``\\u202e``), so nothing is
hidden and nothing is obeyed; `json_printable` does the same to JSON text, keeping it valid JSON.
"""

import re

# C0 controls but tab and newline, DEL, C1 controls (0x9b is CSI on its own), and the invisible format
# characters that reorder or hide text (bidi embeddings, overrides and isolates, marks, zero-width ones).
_CONTROL = re.compile("[\x00-\x08\x0b-\x1f\x7f-\x9f\u061c\u200b-\u200f\u2028-\u202e\u2060-\u2069\ufeff]")
_CONTROL_OR_NEWLINE = re.compile(_CONTROL.pattern[:-1] + "\n\t]")
_STRAY_IN_JSON = re.compile("[\x7f-\x9f\u061c\u200b-\u200f\u2028-\u202e\u2060-\u2069\ufeff]")


def _escape(match: re.Match[str]) -> str:
    code = ord(match.group())
    return f"\\x{code:02x}" if code < 0x100 else f"\\u{code:04x}"


def printable(text: object, *, newlines: bool = True, limit: int | None = None) -> str:
    """``text`` with every control or hiding character shown as an escape; ``newlines=False`` escapes line
    breaks and tabs too (a table cell, a title); past ``limit`` characters it is cut, and says so."""
    s = str(text)
    cut = 0
    if limit is not None and len(s) > limit:
        cut, s = len(s) - limit, s[:limit]
    s = (_CONTROL if newlines else _CONTROL_OR_NEWLINE).sub(_escape, s)
    return f"{s}… ({cut} more characters)" if cut else s


def json_printable(text: str) -> str:
    """JSON text (from json.dumps, which already escapes C0 controls) with the rest escaped as JSON does."""
    return _STRAY_IN_JSON.sub(lambda m: f"\\u{ord(m.group()):04x}", text)
