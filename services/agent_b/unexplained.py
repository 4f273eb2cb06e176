"""A finding the catalogue cannot explain: after it, the catalogue's checks are not asked, the leads go to the operator.

The catalogue's checks tell its causes apart: each described cause expects an answer of each check. A pilot who
reports a finding that none of them expects (the motor test shows a thruster pushing the wrong way round) has found
something only a cause outside the catalogue gives: no described cause explains it, so a further check that tells
described causes apart cannot tell the one that does. Two cases. A cause the operator taught before expects it
(its cases recorded that finding, aura.reasoning.label_models.with_learned): the answer has raised it as any answer
raises the cause that expects it (aura.reasoning.update), and what is left is to put it to the operator. Nothing
expects it: the cause is new, and the operator, who has just seen it, is asked to name it rather than to keep
answering checks whose answers under a new cause are the normal ones (aura.lab.evaluation.ScriptedOperator names a
cause the catalogue lacks when no check is asked).
"""

from aura.common.taxonomy import Taxonomy


def unexplained(answer: tuple[str, str] | None, taxonomy: Taxonomy) -> bool:
    """Whether ``answer`` (check id, value: the dialog's latest event, None where it was no answer) is a finding no
    cause the catalogue describes expects: a catalogue answer other than the check's normal one, which no described
    (not learned) cause gives. Only the latest event: once the operator rejected the leads put to them, the
    catalogue's checks are asked again."""
    if answer is None:
        return False
    check_id, value = answer
    check = taxonomy.checks.get(check_id)
    if check is None or value not in check.answers or value == check.normal:
        return False
    return not any(check.expected_answer(label) == value for label, fault in taxonomy.faults.items()
                   if not fault.learned)


def can_show_unexplained(check_id: str, taxonomy: Taxonomy) -> bool:
    """Whether check ``check_id`` has a finding no described cause gives (the motor test's thruster pushing the wrong
    way round): a check that can describe a cause the catalogue lacks, whatever the catalogued causes expect of it."""
    check = taxonomy.checks.get(check_id)
    return check is not None and any(unexplained((check_id, value), taxonomy) for value in check.answers)

