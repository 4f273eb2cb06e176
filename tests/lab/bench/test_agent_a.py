"""The bench's quick run: every figure present, finite and of the right kind (no figure is asserted)."""

import math

import pytest

from aura.lab.bench.agent_a import run


@pytest.mark.integration
def test_quick_bench_reports_its_figures() -> None:
    figures = run(quick=True, seed=3)
    for name in ("agent_a_ms_p95", "agent_a_llm_overhead_ms_p95", "fallback_s", "fallback_total_s"):
        value = figures[name]
        assert isinstance(value, float) and math.isfinite(value), name
    assert figures["fallback_total_s"] >= figures["fallback_timeout_s"]
    assert figures["agent_a_samples"] == 200
