"""The telemetry benchmark's quick run: it measures the figures `aura bench telemetry --json` reports."""

import pytest

from aura.lab.bench import telemetry as bench


@pytest.mark.integration
def test_quick_bench_reports_the_three_figures() -> None:
    result = bench.run(quick=True, seed=3)
    assert result["ingest_messages"] == 5000
    assert result["messages_per_s"] > 0
    assert result["ingest_samples"] > 0
    assert result["sim_real_time_factor"] > 1.0
    assert result["latency_samples"] > 100
    assert 0.0 < result["latency_p50_ms"] <= result["latency_p99_ms"] <= result["latency_max_ms"]
