"""The paper's evaluation pieces (Section V): a scripted operator who knows the truth, and the CSS rubric.

The scripted operator stands in for the pilot in `aura demo` and `aura bench paper`. It is the only
place that knows the injected fault; it answers the agent's checks truthfully with catalogue values,
never names a label before it confirms the agent's correct hypothesis, and gives up after a turn limit.
"""

from collections.abc import Mapping
from dataclasses import dataclass, field

from aura.common.schemas import CheckAnswer, Confirmation, DialogKind, DialogTurn, SuspectedCause
from aura.common.taxonomy import UNKNOWN, Taxonomy

# The paper ends a dialog at an agreed hypothesis held with over 90% confidence: the leading
# hypothesis is confirmed at once when the agent is that sure of the true cause; below it, the
# operator first answers the check the agent asked for, as a careful pilot would.
CONFIRM_AT = 0.9
# A cause the taxonomy does not know is named once the agent has asked this many checks.
NAME_NEW_CAUSE_AFTER = 3
# The paper's protocol: a dialog that passes this many operator turns fails.
MAX_TURNS = 10


@dataclass
class ScriptedOperator:
    """Answers one session's agent turns as a pilot who has found the true cause would."""

    truth: str
    taxonomy: Taxonomy
    vehicle: str = "rov1"
    description: str = ""  # the operator's own words for a cause the taxonomy does not know
    # What the pilot finds on the checks where the catalogue cannot say (a cause it does not know); on the
    # rest, the catalogue's expected answer under the truth.
    findings: Mapping[str, str] = field(default_factory=dict)
    turns: int = 0
    answered: list[str] = field(default_factory=list)
    _session: str = ""

    @property
    def known_cause(self) -> bool:
        return self.truth in self.taxonomy.faults

    @property
    def gave_up(self) -> bool:
        return self.turns >= MAX_TURNS

    def respond(self, agent_turn: DialogTurn, t: float = 0.0) -> DialogTurn | None:
        """The operator's next message, or None when the dialog is over (confirmed or given up)."""
        if self.gave_up or agent_turn.who != "agent" or agent_turn.kind == "conclusion":
            return None
        self.turns += 1
        self._session = agent_turn.session
        leading = agent_turn.hypotheses[0] if agent_turn.hypotheses else None
        if leading is not None and leading.label == self.truth and (
            leading.probability >= CONFIRM_AT or not agent_turn.check
        ):
            return self._turn(t, "confirm", f"Confirmed: {self.truth}.", confirm=Confirmation(label=self.truth))
        if not self.known_cause and (len(self.answered) >= NAME_NEW_CAUSE_AFTER or not agent_turn.check):
            text = self.description or self.truth.replace("_", " ")
            return self._turn(t, "confirm", f"Found it: {text}.",
                              confirm=Confirmation(label=self.truth, description=text, new=True))
        if agent_turn.check and agent_turn.check in self.taxonomy.checks:
            value = self.findings.get(agent_turn.check) or self.taxonomy.check(agent_turn.check).expected_answer(
                self.truth)
            self.answered.append(agent_turn.check)
            return self._turn(t, "answer", f"{agent_turn.check}: {value}",
                              answer=CheckAnswer(check=agent_turn.check, value=value))
        return self._turn(t, "reject", "That is not it.")

    def _turn(self, t: float, kind: DialogKind, text: str, answer: CheckAnswer | None = None,
              confirm: Confirmation | None = None) -> DialogTurn:
        return DialogTurn(vehicle=self.vehicle, t=t, seq=self.turns, session=self._session, turn=self.turns,
                          who="operator", kind=kind, text=text, answer=answer, confirm=confirm)


def css(suspected: SuspectedCause | None, check: str | None, truth: str, taxonomy: Taxonomy) -> int:
    """The paper's characterisation specificity score, from a structured characterisation.

    1 a wrong cause; 2 descriptive only; 3 the right cause; 4 the right cause and a check that would
    verify it (its answer under that cause differs from a healthy vehicle's); 5 that, with very high
    confidence. 3 and above need the correct label.
    """
    if suspected is None or suspected.label == UNKNOWN:
        return 2
    if suspected.label != truth:
        return 1
    verifies = check is not None and check in taxonomy.checks and (
        taxonomy.check(check).expected_answer(truth) != taxonomy.check(check).normal
    )
    if not verifies:
        return 3
    return 5 if suspected.confidence >= 0.9 else 4
