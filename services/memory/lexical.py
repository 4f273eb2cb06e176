"""Lexical evidence: a tokenizer, an in-process BM25 index, and Qdrant sparse vectors from the same tokens.

Measured here, Qdrant's sparse vectors with the IDF modifier take about 30 ms p95 at 1,000 points and half
a second at 20,000 in embedded local mode, so local mode scores BM25 in process (numpy over posting lists)
and a Qdrant server scores the sparse vectors itself. Both see the same tokens.
"""

import math
import re
import zlib
from collections import Counter
from collections.abc import Callable, Iterable, Mapping

import numpy as np
import numpy.typing as npt

_TOKEN = re.compile(r"[a-z0-9]+")
_STOP = ("a an and are as at be but by for from has have in into is it its of on or so that the their then "
         "there these this to was were when which while with")
STOPWORDS = frozenset(_STOP.split(" "))


def tokens(text: str) -> list[str]:
    out = []
    for word in _TOKEN.findall(text.lower()):
        if word in STOPWORDS:
            continue
        # thrusters ~ thruster: the one stemming rule that matters here
        plural = len(word) > 4 and word.endswith("s") and not word.endswith("ss")
        out.append(word[:-1] if plural else word)
    return out


def token_id(token: str) -> int:
    return zlib.crc32(token.encode()) & 0x7FFFFFFF


def sparse_terms(text: str) -> tuple[list[int], list[float]]:
    """Indices and term frequencies for a Qdrant sparse vector (the IDF modifier supplies the rest)."""
    counts = Counter(token_id(t) for t in tokens(text))
    indices = sorted(counts)
    return indices, [float(counts[i]) for i in indices]


class Bm25Index:
    """Okapi BM25 over documents kept in memory, keyed by id, with exact-match filters on fields."""

    def __init__(self, k1: float = 1.2, b: float = 0.75) -> None:
        self.k1 = k1
        self.b = b
        self._slot: dict[str, int] = {}
        self._ids: list[str | None] = []
        self._length: list[int] = []
        self._fields: list[Mapping[str, str]] = []
        self._postings: dict[str, dict[int, int]] = {}
        # Per-term scores and document lengths as arrays, for the corpus as it is now.
        self._arrays: dict[str, tuple[npt.NDArray[np.int64], npt.NDArray[np.float64]]] = {}
        self._lengths: npt.NDArray[np.float64] | None = None
        self._doc_terms: list[list[str]] = []
        self._live = 0
        self._total_length = 0

    def __len__(self) -> int:
        return self._live

    def add(self, doc_id: str, text: str, fields: Mapping[str, str] | None = None) -> None:
        self.remove(doc_id)
        counts = Counter(tokens(text))
        slot = len(self._ids)
        self._slot[doc_id] = slot
        self._ids.append(doc_id)
        length = sum(counts.values())
        self._length.append(length)
        self._fields.append(dict(fields or {}))
        self._doc_terms.append(list(counts))
        for term, tf in counts.items():
            self._postings.setdefault(term, {})[slot] = tf
        self._live += 1
        self._total_length += length
        self._changed()

    def remove(self, doc_id: str) -> bool:
        slot = self._slot.pop(doc_id, None)
        if slot is None:
            return False
        for term in self._doc_terms[slot]:
            posting = self._postings.get(term)
            if posting is not None:
                posting.pop(slot, None)
        self._ids[slot] = None
        self._doc_terms[slot] = []
        self._live -= 1
        self._total_length -= self._length[slot]
        self._length[slot] = 0
        self._changed()
        return True

    def _changed(self) -> None:
        # Every score depends on the corpus size and mean length, so one document changes them all.
        self._arrays.clear()
        self._lengths = None

    def field(self, doc_id: str, name: str) -> str:
        """A stored document's filterable field (empty if it has none, or the document is gone)."""
        slot = self._slot.get(doc_id)
        return "" if slot is None else self._fields[slot].get(name, "")

    def _term_scores(self, term: str) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.float64]] | None:
        """The slots holding ``term`` and its BM25 score in each, kept until the corpus changes.

        Documents arrive one per confirmed diagnosis while queries come many a minute: scoring each term
        once per corpus leaves a query a few scatter-adds (it was 7 ms at 20,000 documents).
        """
        cached = self._arrays.get(term)
        if cached is None:
            posting = self._postings.get(term)
            if not posting:
                return None
            slots = np.fromiter(posting.keys(), np.int64, len(posting))
            tf = np.fromiter(posting.values(), np.float64, len(posting))
            n = self._live
            avgdl = max(self._total_length / n, 1e-9)
            if self._lengths is None:
                self._lengths = np.asarray(self._length, dtype=np.float64)
            idf = math.log(1.0 + (n - len(slots) + 0.5) / (len(slots) + 0.5))
            norm = self.k1 * (1.0 - self.b + self.b * self._lengths[slots] / avgdl)
            cached = (slots, idf * tf * (self.k1 + 1.0) / (tf + norm))
            self._arrays[term] = cached
        return cached

    def search(self, text: str, limit: int, filters: Mapping[str, str] | None = None) -> list[tuple[str, float]]:
        terms = set(tokens(text))
        if not terms or not self._live:
            return []
        scores = np.zeros(len(self._ids))
        for term in terms:
            found = self._term_scores(term)
            if found is not None:
                slots, term_scores = found
                scores[slots] += term_scores
        candidates = np.flatnonzero(scores > 0)
        order = candidates[np.argsort(-scores[candidates], kind="stable")]
        keep: Callable[[int], bool] = (lambda _s: True) if not filters else (
            lambda s: all(self._fields[s].get(k) == v for k, v in filters.items()))
        out: list[tuple[str, float]] = []
        for slot in order:
            doc_id = self._ids[int(slot)]
            if doc_id is None or not keep(int(slot)):
                continue
            out.append((doc_id, float(scores[slot])))
            if len(out) >= limit:
                break
        return out


def rrf(rankings: Iterable[list[str]], k: int = 60, weights: Iterable[float] | None = None) -> list[tuple[str, float]]:
    """Reciprocal rank fusion: each ranking adds weight / (k + rank) to the ids it ranks (rank from 1)."""
    lists = list(rankings)
    ws = list(weights) if weights is not None else [1.0] * len(lists)
    fused: dict[str, float] = {}
    for ranking, w in zip(lists, ws, strict=True):
        for rank, doc_id in enumerate(ranking, start=1):
            fused[doc_id] = fused.get(doc_id, 0.0) + w / (k + rank)
    return sorted(fused.items(), key=lambda item: (-item[1], item[0]))
