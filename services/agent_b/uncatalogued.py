"""A look that describes a cause the catalogue may lack, asked once where the answers went against the lead.

What tells a cause the operator names outside the taxonomy (its telling check, aura.services.agent_b.taught) is what
the pilot found on the checks of its cases; a first encounter's dialog asks only the checks that tell the catalogued
causes apart, whose answers under a new cause are the normal ones, so its case records nothing that tells it, and
from its 2nd encounter on it is named with no check that verifies it. So where the pilot's first answer went against
the cause the reading led with (a check that confirms it came back normal), the anomaly may be a cause the catalogue
does not describe, and the next question is, once a dialog, a check none of the leads speaks for: one that confirms a
catalogued cause showing on the anomaly's channels, the most answers first (the most a finding could say). Where the
new cause is the truth, the operator names it as soon as the catalogue is exhausted anyway, and its case now holds
the finding. Where the catalogue asks nothing (the leader is put to the operator), nothing is asked; nor where memory
holds a case this near (``NEAR``): the anomaly is one memory has met (a taught cause's own look is
aura.services.agent_b.taught's), and there the look cost the development seasons turns it never paid back
(EVALUATION.md, "A first encounter that records what tells a new cause").
"""

from collections.abc import Mapping, Sequence

from aura import reasoning
from aura.common.schemas import RetrievedCase
from aura.common.taxonomy import UNKNOWN, Taxonomy
from aura.services.agent_b.taught import untried
from aura.services.agent_b.unexplained import can_show_unexplained

# A memory case this alike (where a case starts to carry weight) says the anomaly is one memory has met: no look.
NEAR = reasoning.DEFAULT_WEIGHTS.case_ramp[0]


def overturned(lead: str | None, answers: Sequence[tuple[str, str]], taxonomy: Taxonomy) -> list[int]:
    """Which answers (by index) were the normal one on a check that confirms ``lead``, a catalogued cause."""
    fault = taxonomy.faults.get(lead) if lead is not None else None
    if lead is None or fault is None or fault.learned:
        return []
    out = []
    for i, (check_id, value) in enumerate(answers):
        check = taxonomy.checks.get(check_id)
        if check is not None and check_id in (*fault.confirm, *fault.rule_out) and (
                check.expected_answer(lead) != check.normal and value == check.normal):
            out.append(i)
    return out


def describing_check(before: Mapping[str, float], taxonomy: Taxonomy, answers: Sequence[tuple[str, str]],
                     contributions: Mapping[str, float], *, catalogue: str | None,
                     cases: Sequence[RetrievedCase] = ()) -> str | None:
    """The check to ask instead of the catalogue's ``catalogue``, or None: right after the first answer that went
    against ``before``'s leader (the belief before any answer), a check that confirms a catalogued cause showing on
    the anomaly's channels and none of the leads expects anything of, or that can show a finding no catalogued cause
    gives (aura.services.agent_b.unexplained; see the module)."""
    if catalogue is None or not answers or any(c.score >= NEAR for c in reasoning.relevant(cases)):
        return None
    ordered = sorted((k for k, p in before.items() if p > 0.0 and k != UNKNOWN), key=lambda k: (-before[k], k))
    lead = ordered[0] if ordered else None
    against = overturned(lead, answers, taxonomy)
    if against != [len(answers) - 1]:  # once a dialog: only where the latest answer is the first against it
        return None
    asked = [c for c, _ in answers]
    leads = ordered[:2]
    for check_id in untried("", taxonomy, None, asked, contributions):
        check = taxonomy.checks[check_id]
        # or one with a finding no catalogued cause gives, which describes a new cause whatever the leads expect
        if all(check.expected_answer(k) == check.normal for k in leads) or can_show_unexplained(check_id, taxonomy):
            return check_id
    return None
