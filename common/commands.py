"""The operator's words, parsed: pure functions from a typed line to a command, and from a command to a payload.

`aura operator` and `aura console` share them, so a line means the same in the terminal and on the page.

Grammar (case-insensitive command words; the rest is kept as typed)::

    answer [CHECK] VALUE        the check's catalogue value; CHECK defaults to the one the agent asked
    VALUE                       the same, when VALUE is one of the asked check's answers
    context TEXT                what you see that the sensors cannot (also: plain text)
    challenge TEXT              doubt the agent's leading hypothesis
    confirm LABEL               an existing cause
    confirm new "CAUSE"         a new cause in your own words
    reject [LABEL]              drop a hypothesis (default: the leading one)
    false alarm                 nothing is wrong; the detector is told
    nominal on|off              mark running as operator-verified normal (or not) for the detector
    sessions | use ID|N | show | help | quit
"""

import re
import shlex
from dataclasses import dataclass
from typing import Literal

from aura.common.schemas import (
    DESCRIPTION_MAX,
    OPERATOR_TEXT_MAX,
    RESERVED_LABELS,
    CheckAnswer,
    Confirmation,
    Control,
    DialogTurn,
    checked,
)
from aura.common.taxonomy import Taxonomy


@dataclass(frozen=True)
class Say:
    """A message to the agent in the current session."""

    kind: Literal["answer", "context", "challenge", "confirm", "reject", "false_alarm"]
    text: str = ""
    answer: CheckAnswer | None = None
    confirm: Confirmation | None = None


@dataclass(frozen=True)
class Nominal:
    on: bool


@dataclass(frozen=True)
class Local:
    """A command for the client itself."""

    what: Literal["sessions", "use", "show", "help", "quit"]
    arg: str = ""


@dataclass(frozen=True)
class Problem:
    message: str


Command = Say | Nominal | Local | Problem

_LOCAL = {"sessions": "sessions", "ls": "sessions", "list": "sessions", "use": "use", "open": "use",
          "session": "use", "show": "show", "history": "show", "help": "help", "?": "help", "quit": "quit",
          "exit": "quit", "q": "quit"}


def _slug(words: str) -> str:
    """A new label from the operator's words: 'Camera housing flooded' -> camera_housing_flooded."""
    slug = re.sub(r"[^a-z0-9]+", "_", words.lower()).strip("_") or "operator_cause"
    if not slug[0].isalpha():
        slug = f"cause_{slug}"
    return slug[:64].rstrip("_")


def parse(line: str, taxonomy: Taxonomy, asked: str | None = None, known_labels: tuple[str, ...] = ()) -> Command:
    """What the operator meant by ``line``; ``asked`` is the check the agent asked for last."""
    text = line.strip()
    if not text:
        return Problem("type a reply, or 'help'")
    if len(text) > OPERATOR_TEXT_MAX:
        return Problem(f"that is {len(text)} characters; a reply holds at most {OPERATOR_TEXT_MAX}: say it shorter")
    head, _, rest = text.partition(" ")
    word = head.lower()
    rest = rest.strip()
    labels = (*taxonomy.labels, *known_labels)
    if word in _LOCAL:
        return Local(_LOCAL[word], rest)  # type: ignore[arg-type]
    if word in ("answer", "a"):
        return _answer(rest.split(), taxonomy, asked)
    if word in ("context", "note", "c"):
        return Say("context", rest) if rest else Problem("context needs the text of what you see")
    if word in ("challenge", "why"):
        return Say("challenge", rest or "I doubt the leading hypothesis.")
    if word == "confirm":
        return _confirm(rest, labels)
    if word == "reject":
        label = rest.lower()
        if label and label not in labels and label != "unknown":
            return Problem(f"unknown label {label!r}; known: {', '.join(labels)}")
        return Say("reject", label)
    if word in ("false_alarm", "fa") or (word == "false" and rest.lower() in ("alarm", "positive")):
        return Say("false_alarm", "false alarm")
    if word == "nominal":
        state = rest.lower()
        if state in ("on", "yes", "true", "1"):
            return Nominal(True)
        if state in ("off", "no", "false", "0"):
            return Nominal(False)
        return Problem("nominal takes on or off")
    if asked and asked in taxonomy.checks and text in taxonomy.check(asked).answers:
        return Say("answer", f"{asked} = {text}", answer=CheckAnswer(check=asked, value=text))
    return Say("context", text)  # free text is context: data for the agent, never a command


def _answer(words: list[str], taxonomy: Taxonomy, asked: str | None) -> Command:
    if len(words) == 1:
        check_id, value = asked, words[0]
        if check_id is None:
            return Problem("no check was asked; write: answer CHECK VALUE")
    elif len(words) == 2:
        check_id, value = words
    else:
        return Problem("write: answer [CHECK] VALUE")
    check = taxonomy.checks.get(check_id)
    if check is None:
        return Problem(f"unknown check {check_id!r}; known: {', '.join(taxonomy.checks)}")
    if value not in check.answers:
        return Problem(f"{check.id} answers are {', '.join(check.answers)}")
    return Say("answer", f"{check.id} = {value}", answer=CheckAnswer(check=check.id, value=value))


def _confirm(rest: str, labels: tuple[str, ...]) -> Command:
    if not rest:
        return Problem("confirm LABEL, or confirm new \"the cause in your words\"")
    first, _, more = rest.partition(" ")
    if first.lower() == "new":
        try:
            words = " ".join(shlex.split(more))
        except ValueError:
            words = more.strip().strip("\"'")
        if not words:
            return Problem("confirm new needs the cause in your own words")
        if len(words) > DESCRIPTION_MAX:
            return Problem(f"a new cause is described in at most {DESCRIPTION_MAX} characters (this is {len(words)})")
        if _slug(words) in RESERVED_LABELS:
            return Problem(f"{_slug(words)!r} is AURA's own word, not a cause: for nothing wrong say 'false alarm'; "
                           "for a cause you found, describe it")
        return Say("confirm", words, confirm=Confirmation(label=_slug(words), description=words, new=True))
    label = rest.lower()
    if label not in labels and label != "unknown":
        return Problem(f"unknown label {label!r}; known: {', '.join(labels)}; or confirm new \"...\"")
    return Say("confirm", label, confirm=Confirmation(label=label))


def to_turn(say: Say, session: str, *, turn: int, t: float, seq: int, vehicle: str) -> DialogTurn:
    """The aura.dialog/1 payload for a message; ``turn`` is the next number after the last one seen.

    PayloadError (a ValueError) says what a reader would refuse in it, before it is sent."""
    return checked(DialogTurn(vehicle=vehicle, t=t, seq=seq, session=session, turn=turn, who="operator",
                              kind=say.kind, text=say.text, answer=say.answer, confirm=say.confirm))


def to_control(nominal: Nominal, *, t: float, seq: int, vehicle: str) -> Control:
    return Control(vehicle=vehicle, t=t, seq=seq, command="nominal", nominal=nominal.on, by="operator")


def parse_command(line: str, *, session: str, turn: int, check: str | None = None, taxonomy: Taxonomy | None = None,
                  vehicle: str = "rov1", t: float = 0.0, seq: int = 0) -> DialogTurn | None:
    """One typed line as the operator's dialog turn, for scripted and embedded use.

    Raises ValueError saying what is wrong with the line; None for a line that is not a message to the
    agent (nominal on/off, or a client command such as 'sessions').
    """
    from aura.common.taxonomy import load_taxonomy

    command = parse(line, taxonomy or load_taxonomy(), check)
    if isinstance(command, Problem):
        raise ValueError(command.message)
    if not isinstance(command, Say):
        return None
    return to_turn(command, session, turn=turn, t=t, seq=seq, vehicle=vehicle)
