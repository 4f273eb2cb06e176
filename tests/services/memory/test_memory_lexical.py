"""Lexical evidence and reciprocal rank fusion."""

import pytest

from aura.services.memory.lexical import Bm25Index, rrf, sparse_terms, tokens


def test_tokens_fold_case_plurals_and_stopwords() -> None:
    assert tokens("The Thrusters and the heading") == ["thruster", "heading"]


def test_bm25_ranks_the_matching_document_first_and_filters() -> None:
    index = Bm25Index()
    index.add("a", "compass heading wrong near steel rebar", {"label": "magnetic_interference"})
    index.add("b", "thruster output uneven one thruster dead", {"label": "thruster_failure"})
    index.add("c", "vehicle sinks depth hold vertical thrusters", {"label": "buoyancy_loss"})
    assert [d for d, _ in index.search("heading compass", 3)] == ["a"]
    assert index.search("thruster", 3)[0][0] == "b"
    assert index.search("thruster", 3, {"label": "buoyancy_loss"})[0][0] == "c"
    assert index.search("thruster", 3, {"label": "nothing"}) == []


def test_bm25_rare_terms_weigh_more_and_replacing_a_document_keeps_one() -> None:
    index = Bm25Index()
    for i in range(10):
        index.add(f"common{i}", "thruster thruster output")
    index.add("rare", "thruster tether")
    assert index.search("tether thruster", 1)[0][0] == "rare"
    index.add("rare", "nothing in common")
    assert len(index) == 11
    assert all(d != "rare" for d, _ in index.search("tether", 5))
    assert index.remove("rare")
    assert not index.remove("rare")
    assert len(index) == 10


def test_sparse_terms_count_repeats() -> None:
    indices, values = sparse_terms("heading heading yaw")
    assert len(indices) == 2
    assert sorted(values) == [1.0, 2.0]
    assert indices == sorted(indices)


def test_rrf_sums_reciprocal_ranks() -> None:
    fused = dict(rrf([["a", "b"], ["b", "c"]], k=60))
    assert fused["b"] == pytest.approx(1 / 62 + 1 / 61)
    assert fused["a"] == pytest.approx(1 / 61)
    assert max(fused, key=lambda key: fused[key]) == "b"
    assert rrf([]) == []
