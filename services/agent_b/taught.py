"""The check that tells a taught cause: what Agent B asks when a cause the operator taught is among the leads.

A cause outside the taxonomy has no catalogue check of its own; what tells it is what the pilot found on the checks
of its confirmed cases (:attr:`~aura.common.schemas.LabelModel.findings`). The catalogue's information gain cannot
see that (it is reckoned first over the causes the catalogue describes), so while a taught cause is among the
leads its telling check is asked instead: the check whose recorded finding for it (not the normal answer) differs
most, by belief, from what the other leading causes expect. Where its cases showed no finding yet, a check none of
its cases was asked is tried, first those that confirm the catalogued causes showing on the anomaly's channels (a
lighter vehicle shows on the channels, and the checks, of a heavier one), so that its next case records what tells
it: once a dialog at most, and only where it tells nearly as much as the catalogue's own check (each such look
cost the development seasons more turns than the findings it recorded gave back). Where the catalogue asks nothing
(the leader is put to the operator), nothing is asked. The answer is weighed as any other
(:func:`aura.reasoning.update`): a matching finding raises the taught cause, a contrary one lowers it, and no case
overrides the operator's answer.
"""

from collections.abc import Iterable, Mapping, Sequence

from aura import reasoning
from aura.common.channels import HORIZONTAL_SERVOS, VERTICAL_SERVOS
from aura.common.schemas import LabelModel
from aura.common.taxonomy import UNKNOWN, Fault, Taxonomy

# A taught cause counts as a lead when it is among the TOP causes by belief and holds at least LEAD of it. Chosen on
# the development seasons (EVALUATION.md).
TOP = 2
LEAD = 0.1
# Where its cases showed no telling finding, a check none of them was asked is tried if it tells at least this share
# of what the catalogue's own check would.
EXPLORE_SHARE = 0.7


def taught_leads(belief: Mapping[str, float], taxonomy: Taxonomy) -> list[str]:
    """The taught causes among the leads, the likeliest first."""
    ordered = sorted((k for k, p in belief.items() if p > 0.0 and k != UNKNOWN), key=lambda k: (-belief[k], k))
    return [k for k in ordered[:TOP] if belief[k] >= LEAD and k in taxonomy.faults and taxonomy.faults[k].learned]


def telling(label: str, belief: Mapping[str, float], taxonomy: Taxonomy, findings: Mapping[str, str],
            asked: Iterable[str]) -> str | None:
    """The check not asked yet on which ``label``'s recorded finding (not the normal answer) is furthest, by
    belief, from what the other causes expect; None where none is left, or none tells it from them."""
    done = set(asked)
    best: tuple[float, int, str] | None = None
    for order, (check_id, check) in enumerate(taxonomy.checks.items()):
        finding = findings.get(check_id)
        if check_id in done or finding is None or finding == check.normal or finding not in check.answers:
            continue
        apart = sum(p for k, p in belief.items() if k not in (label, UNKNOWN) and check.expected_answer(k) != finding)
        if apart > 0.0 and (best is None or (apart, -order) > best[:2]):
            best = (apart, -order, check_id)
    return best[2] if best else None


def relevance(fault: Fault, contributions: Mapping[str, float]) -> float:
    """The share of an anomaly's MD² on the channels ``fault`` shows on (a thruster output by its layer)."""
    def group(channel: str) -> str:
        return ("servo_vertical" if channel in VERTICAL_SERVOS else "servo_horizontal" if channel in HORIZONTAL_SERVOS
                else channel)
    return sum(share for channel, share in contributions.items() if group(channel) in fault.channels)


def untried(label: str, taxonomy: Taxonomy, model: LabelModel | None, asked: Iterable[str],
            contributions: Mapping[str, float]) -> list[str]:
    """The checks none of ``label``'s cases was asked (nor this dialog) that confirm a catalogued cause showing on the
    channels this anomaly shows on: the most of them first; among those, the checks with the most answers (the most
    a finding could say), then the catalogue's order."""
    done = set(asked) | set(model.findings if model else {})
    order = {c: i for i, c in enumerate(taxonomy.checks)}
    best: dict[str, float] = {}
    for fault in taxonomy.faults.values():
        if fault.learned or fault.label == label:
            continue
        share = relevance(fault, contributions)
        for check_id in (*fault.confirm, *fault.rule_out):
            if check_id in taxonomy.checks and check_id not in done and share > 0.0:
                best[check_id] = max(best.get(check_id, 0.0), share)
    return sorted(best, key=lambda c: (-round(best[c], 2), -len(taxonomy.checks[c].answers), order[c]))


def _gain(check_id: str, belief: Mapping[str, float], taxonomy: Taxonomy, noise: float) -> float:
    return reasoning.information_gain(belief, taxonomy.checks[check_id], noise, taxonomy)


def model_of(label: str, models: Sequence[LabelModel]) -> LabelModel | None:
    """The latest learned model of ``label`` among ``models`` (a session's characterisations' in order)."""
    found = [m for m in models if m.label == label and m.learned]
    return found[-1] if found else None


def taught_check(belief: Mapping[str, float], taxonomy: Taxonomy, models: Sequence[LabelModel],
                 asked: Iterable[str], contributions: Mapping[str, float] | None = None, *,
                 catalogue: str | None = "", noise: float = 0.1) -> str | None:
    """The check to ask for the likeliest taught cause among the leads (see the module), or None: then the
    catalogue's own choice ``catalogue`` stands. Where the catalogue asks nothing (None: no check tells the leads
    apart, the leader is put to the operator), nothing is asked either: the operator confirms or names the cause.
    A check none of its cases tried is asked once a dialog at most (each costs the pilot a look)."""
    if catalogue is None:
        return None
    done = list(asked)
    for label in taught_leads(belief, taxonomy):
        model = model_of(label, models)
        findings = model.findings if model else {}
        found = telling(label, belief, taxonomy, findings, done)
        shown = any(a != taxonomy.checks[c].normal for c, a in findings.items() if c in taxonomy.checks)
        if found is None and not shown and all(c in findings for c in done):
            # tried where it costs the dialog little: told nearly as much as the catalogue's own check tells
            floor = EXPLORE_SHARE * _gain(catalogue, belief, taxonomy, noise) if catalogue else 0.0
            found = next((c for c in untried(label, taxonomy, model, done, contributions or {})
                          if _gain(c, belief, taxonomy, noise) >= floor), None)
        if found is not None:
            return found
    return None
