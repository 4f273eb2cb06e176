"""Agent B's settings: the `[agent_b]` section of AURA's configuration file."""

from typing import Annotated, Literal

import msgspec

Positive = Annotated[float, msgspec.Meta(gt=0.0)]


class AgentBSettings(msgspec.Struct, kw_only=True, forbid_unknown_fields=True):
    llm: Literal["rules", "ollama"] = "rules"  # the deterministic backend is the embedded default
    model: str = "gemma3:27b"
    ollama_host: str | None = None  # None: the LLM settings' own default (OLLAMA_HOST or localhost)
    llm_timeout: Positive = 60.0  # one deadline per LLM answer, retries included
    llm_cooldown: Positive = 30.0  # after a timeout or an unreachable server, rules only for this long (s)
    state_dir: str = "state/agent_b"  # one file per dialog session
    plots: bool = True  # attach a residual picture (PNG in <state_dir>/plots) to a session's first turn
    knowledge_k: Annotated[int, msgspec.Meta(ge=1, le=20)] = 3  # hits per search query
    max_queries: Annotated[int, msgspec.Meta(ge=1, le=8)] = 4
    search_timeout: Positive = 2.0  # seconds to wait for the knowledge queryable
    resend_initial: Positive = 1.0  # first wait before a diagnosis is sent again (s, wall clock)
    resend_max: Positive = 30.0  # the backoff's ceiling
    # One fault, one session (agent_b.joining): a later anomaly joins an open session only if this alike to it
    # (reasoning.similarity; 0.6 is where memory's past case counts as the same fault) and the session has not
    # been quiet (no operator turn) for longer than join_quiet_s of vehicle time.
    join_similarity: Annotated[float, msgspec.Meta(ge=0.0, le=1.0)] = 0.6
    join_quiet_s: Positive = 120.0
    answer_noise: Annotated[float, msgspec.Meta(gt=0.0, lt=0.5)] = 0.1  # chance an operator misses a sign
