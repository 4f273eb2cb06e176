"""Settings of Agent A: the ``[agent_a]`` section (and its ``[agent_a.llm]`` table) of AURA's configuration.

For example::

    [agent_a]
    k = 3                   # past cases asked of memory
    search_timeout_s = 0.5

    [agent_a.llm]
    backend = "ollama"      # or "rules" (the default): deterministic, no LLM at all
    model = "gemma3:4b"
    host = "http://gpu-host:11434"   # unset: OLLAMA_HOST, else http://127.0.0.1:11434
    timeout_s = 20          # one deadline per characterisation, retries included

The flags of ``aura agent-a`` (``--llm``, ``--model``, ``--ollama-host``, ``--timeout``) override these.
"""

from typing import Annotated

import msgspec

from aura.common.llm import LLMSettings


def _llm() -> LLMSettings:
    return LLMSettings(model="gemma3:4b", timeout_s=20.0)  # the paper's 4-12B class


class AgentASettings(msgspec.Struct, kw_only=True, forbid_unknown_fields=True):
    llm: LLMSettings = msgspec.field(default_factory=_llm)
    k: Annotated[int, msgspec.Meta(ge=1, le=20)] = 3  # past cases asked of memory
    search_timeout_s: Annotated[float, msgspec.Meta(gt=0.0)] = 0.5  # memory down: characterise without cases
    # A case whose anomaly is less similar than this to the one at hand (reasoning.similarity) is not relevant.
    min_case_score: Annotated[float, msgspec.Meta(ge=0.0)] = 0.6
    # With no relevant case the rules name the taxonomy cause whose residual pattern fits only when it is
    # clearly ahead: a belief of at least pattern_min_probability and pattern_lead times the runner-up's.
    # (On the simulated faults `aura calibrate-cues` flies at seeds 11 and 12, leaders held at 0.4 to 0.5 were
    # right 7 times in 10: a right cause with its check spares the pilot more than a wrong one costs, one answer.)
    # False gives the paper's Agent A, which only transcribes until an operator has confirmed a case.
    name_cause_from_patterns: bool = True
    pattern_min_probability: Annotated[float, msgspec.Meta(ge=0.0, le=1.0)] = 0.4
    pattern_lead: Annotated[float, msgspec.Meta(ge=1.0)] = 2.0
    # The causes an LLM may name: the labels of relevant cases and, with name_cause_from_patterns, the rules'
    # candidates: at most max_candidates taxonomy causes holding candidate_share of the leader's belief.
    candidate_share: Annotated[float, msgspec.Meta(gt=0.0, le=1.0)] = 0.25
    max_candidates: Annotated[int, msgspec.Meta(ge=1, le=10)] = 3
    max_facts: Annotated[int, msgspec.Meta(ge=1, le=20)] = 5
    # More anomalies than this waiting: the rules answer at once rather than let the LLM's latency pile up.
    max_backlog_for_llm: Annotated[int, msgspec.Meta(ge=0)] = 3
    seen_anomalies: Annotated[int, msgspec.Meta(ge=1)] = 1000  # ids remembered to ignore repeats
