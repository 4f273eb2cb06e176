"""The quick bench runs end to end and reports figures that hang together (no figure is asserted as fast)."""

from aura.common.taxonomy import load_taxonomy
from aura.lab.bench.agent_b import library, percentile, run


def test_quick_bench_reports_agent_b_figures() -> None:
    figures = run(quick=True, seed=1)
    p50, p95, top = figures["agent_b_turn_ms_p50"], figures["agent_b_turn_ms_p95"], figures["agent_b_turn_ms_max"]
    assert 0.0 < p50 <= p95 <= top
    assert figures["agent_b_sessions"] == 2 * len(load_taxonomy().labels)
    assert figures["agent_b_turns_timed"] >= 2 * figures["agent_b_sessions"]
    assert 0.0 <= figures["agent_b_diagnosis_accuracy"] <= 1.0
    # a primed characterisation never needs more of the operator than a first encounter does
    assert figures["agent_b_dialog_turns_primed"] <= figures["agent_b_dialog_turns_first_encounter"]
    assert figures["agent_b_fallback_s"] >= 0.0


def test_percentile_and_library() -> None:
    assert percentile([5.0, 1.0, 3.0, 2.0, 4.0], 50) == 3.0
    assert percentile([], 95) == 0.0
    hits = library(load_taxonomy())("compass heading steel magnetic", 2)
    assert len(hits) == 2 and hits[0].score >= hits[1].score
