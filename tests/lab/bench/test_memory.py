"""The bench's quick run: every figure present and in range (no figure is asserted: they come from a bench)."""

import pytest

from aura.lab.bench.memory import _fault_spec, run


def test_fault_specs_differ_in_side_between_primed_and_held_out() -> None:
    import random

    rng = random.Random(0)
    primed = {_fault_spec("thruster_failure", 1.0, True, rng) for _ in range(20)}
    held = {_fault_spec("thruster_failure", 1.0, False, rng) for _ in range(20)}
    assert primed and held and not primed & held
    assert _fault_spec("magnetic_interference", 2.0, False, rng) == "magnetic_interference:bias=-40.0"


@pytest.mark.slow
def test_the_quick_bench_reports_every_figure() -> None:
    result = run(quick=True, seed=3)
    assert result["primed_cases"] == 4
    recall = result["recall_at_3"]
    assert recall is None or 0.0 <= float(recall) <= 1.0
    p95 = result["query_p95_ms"]
    assert isinstance(p95, dict) and set(p95) == {"200"} and p95["200"] > 0
    lexical = result["lexical_p95_ms"]
    assert isinstance(lexical, dict) and len(lexical) == 2
    backends = result["recall_at_3_by_backend"]
    assert isinstance(backends, dict) and "none" in backends and any(k.startswith("ollama") for k in backends)
