"""The Qdrant store behind memory: the ``cases`` and ``knowledge`` collections, searched by fused evidence.

The same code drives qdrant-client's embedded local mode (a folder, one process at a time) and a Qdrant
server (a URL). Each collection records in its metadata the embedding model and dimension it was built
with and the signature's version; opening it with others is a clear error naming the re-index command.
Evidence per query (signature vector, dense embedding, lexical match) is ranked separately and fused by
reciprocal rank fusion, each kind weighted as [memory.weights] says.
"""

import logging
import pickle
import sqlite3
import uuid
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, TypeVar

import msgspec
from qdrant_client import QdrantClient
from qdrant_client import models as qm
from qdrant_client.http.exceptions import ApiException

from aura.common.logs import Throttled
from aura.common.schemas import SearchHit
from aura.services.memory.config import MemorySettings
from aura.services.memory.distill import Case, case_from_payload
from aura.services.memory.embed import Embedder, EmbeddingError
from aura.services.memory.lexical import Bm25Index, rrf, sparse_terms
from aura.services.memory.signature import load_spec

log = logging.getLogger("aura.memory.store")

Kind = Literal["cases", "knowledge"]
SIGNATURE = "signature"
DENSE = "text"
LEXICAL = "lexical"
REINDEX_COMMAND = "aura memory reindex"
# Payload fields a query may filter on, exactly (the same in Qdrant and in the in-process BM25).
FILTERABLE = ("vehicle", "label", "frame", "mode", "session", "source", "title")
_BATCH = 256

T = TypeVar("T")
# (point id, payload, lexical document, text to embed, signature vector)
_Item = tuple[str, dict[str, Any], str, str, list[float] | None]
# Best first: (point id, root-cause label; empty for knowledge chunks)
_Ranking = list[tuple[str, str]]

# What qdrant-client raises when a store cannot be read or written: its own API errors (server), and in
# local mode the errors of its JSON metadata, its sqlite files and their pickled points, or its lock.
STORE_ERRORS: tuple[type[BaseException], ...] = (
    ApiException, ValueError, RuntimeError, OSError, sqlite3.Error, pickle.UnpicklingError, KeyError, EOFError,
)


class StoreError(RuntimeError):
    """The store cannot be used as it is; the message says where, why and what to do."""


class EmbeddingMismatchError(StoreError):
    """A collection built with another embedding model, dimension or signature version."""


class QueryError(ValueError):
    """A query memory cannot answer as asked (e.g. a filter on a field that is not filterable)."""


def _describe_open_error(where: str, exc: BaseException) -> str:
    text = str(exc)
    if "already accessed by another instance" in text:
        return (f"the store in {where} is held by another process (a running `aura memory`?): qdrant's local "
                "mode allows one process per folder. Stop it, or point [memory] url at a Qdrant server.")
    return (f"the store in {where} cannot be opened ({type(exc).__name__}: {text}). It was left untouched: "
            "move it aside to start afresh and restore cases with `aura memory import`.")


def open_client(settings: MemorySettings) -> tuple[QdrantClient, str]:
    if settings.url:
        where = settings.url
        try:
            # The version check would run on a thread of its own and fail there; get_collections asks instead.
            client = QdrantClient(url=settings.url, timeout=10, check_compatibility=False)
            client.get_collections()
        except STORE_ERRORS as exc:
            raise StoreError(f"the Qdrant server at {where} did not answer: {exc}") from None
        return client, where
    path = Path(settings.data_dir) / "qdrant"
    where = str(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
        if _held_elsewhere(path / ".lock"):
            raise StoreError(_describe_open_error(where, RuntimeError("already accessed by another instance")))
        return QdrantClient(path=where), where
    except STORE_ERRORS as exc:
        raise StoreError(_describe_open_error(where, exc)) from None


def _held_elsewhere(lock: Path) -> bool:
    """Whether another process (or client) holds the local store's lock, asked without taking it for long.

    Asked first because qdrant-client leaves its lock file open when it finds the folder taken.
    """
    import fcntl

    if not lock.exists():
        return False
    with lock.open("rb") as handle:
        try:
            fcntl.flock(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return True
        fcntl.flock(handle.fileno(), fcntl.LOCK_UN)
    return False


def _filter(filters: Mapping[str, str]) -> qm.Filter | None:
    if not filters:
        return None
    return qm.Filter(must=[qm.FieldCondition(key=k, match=qm.MatchValue(value=v)) for k, v in filters.items()])


def check_filters(filters: Mapping[str, str]) -> None:
    bad = [k for k in filters if k not in FILTERABLE]
    if bad:
        raise QueryError(f"cannot filter on {', '.join(bad)}; filterable: {', '.join(FILTERABLE)}")


def _fields(payload: Mapping[str, Any]) -> dict[str, str]:
    return {k: v for k in FILTERABLE if isinstance(v := payload.get(k), str)}


def point_id(text: str) -> str:
    return str(uuid.uuid5(uuid.NAMESPACE_URL, text))


@dataclass
class Chunk:
    """One piece of a knowledge document."""

    id: str
    text: str
    payload: dict[str, Any]


@dataclass
class Store:
    settings: MemorySettings
    embedder: Embedder | None
    client: QdrantClient
    where: str
    lexical: Literal["bm25", "sparse"]
    _bm25: dict[str, Bm25Index] = field(default_factory=dict)
    _throttle: Throttled = field(default_factory=lambda: Throttled(log))

    # --- opening ---------------------------------------------------------------------------------------

    @classmethod
    def open(cls, settings: MemorySettings, embedder: Embedder | None, *, check: bool = True) -> "Store":
        client, where = open_client(settings)
        # Qdrant's sparse search is slow in local mode (see lexical.py): BM25 in process there.
        lexical: Literal["bm25", "sparse"] = (
            ("sparse" if settings.url else "bm25") if settings.lexical == "auto" else settings.lexical)
        store = cls(settings, embedder, client, where, lexical)
        try:
            kinds: tuple[Kind, ...] = ("cases", "knowledge")
            for kind in kinds:
                store._ensure(kind, check=check)
            if lexical == "bm25":
                for kind in kinds:
                    store._load_bm25(kind)
        except StoreError:
            store.close()
            raise
        except STORE_ERRORS as exc:
            store.close()
            raise StoreError(_describe_open_error(where, exc)) from None
        return store

    def close(self) -> None:
        try:
            self.client.close()
        except STORE_ERRORS as exc:
            log.warning("closing the store in %s: %s", self.where, exc)

    def collection(self, kind: Kind) -> str:
        return self.settings.cases_collection if kind == "cases" else self.settings.knowledge_collection

    def _wanted_metadata(self, kind: Kind, found: Mapping[str, Any] | None = None) -> dict[str, Any]:
        meta: dict[str, Any] = {"aura_kind": kind, "embedding": "none", "embedding_dim": 0}
        if self.embedder is not None:
            try:
                meta.update(embedding=self.embedder.name, embedding_dim=self.embedder.dimension())
            except EmbeddingError as exc:
                if found is None or found.get("embedding") != self.embedder.name:
                    raise StoreError(f"cannot learn the embedding dimension: {exc}") from None
                # The model is down but the collection says what it was built with: serve without it
                # for now (retrieval works without the dense evidence) rather than not at all.
                self._throttle.warning("embed-open", "embedding backend down at start (%s); trusting the "
                                       "collection's record of %s", exc, self.embedder.name)
                meta.update(embedding=self.embedder.name, embedding_dim=found.get("embedding_dim"))
        if kind == "cases":
            spec = load_spec()
            meta.update(signature_version=spec.version, signature_dim=spec.dimension)
        return meta

    def _create(self, kind: Kind, meta: Mapping[str, Any]) -> None:
        vectors: dict[str, qm.VectorParams] = {}
        if kind == "cases":
            vectors[SIGNATURE] = qm.VectorParams(size=int(meta["signature_dim"]), distance=qm.Distance.COSINE)
        if int(meta["embedding_dim"]) > 0:
            vectors[DENSE] = qm.VectorParams(size=int(meta["embedding_dim"]), distance=qm.Distance.COSINE)
        self.client.create_collection(
            self.collection(kind), vectors_config=vectors,
            sparse_vectors_config={LEXICAL: qm.SparseVectorParams(modifier=qm.Modifier.IDF)},
            metadata=dict(meta),
        )
        log.info("created collection %s in %s (embedding %s)", self.collection(kind), self.where, meta["embedding"])

    def _ensure(self, kind: Kind, *, check: bool = True) -> None:
        name = self.collection(kind)
        if not self.client.collection_exists(name):
            self._create(kind, self._wanted_metadata(kind))
            return
        found = self.client.get_collection(name).config.metadata or {}
        wanted = self._wanted_metadata(kind, found)
        keys = ("embedding", "embedding_dim", "signature_version", "signature_dim")
        differs = [k for k in keys if k in wanted and found.get(k) != wanted[k]]
        if differs and check:
            built = f"{found.get('embedding', '?')} ({found.get('embedding_dim', '?')} dims)"
            if "signature_version" in differs:
                built += f", signature v{found.get('signature_version', '?')}"
            raise EmbeddingMismatchError(
                f"collection {name!r} in {self.where} was built with embedding {built}; this memory is set up "
                f"with {wanted['embedding']} ({wanted['embedding_dim']} dims)"
                + (f", signature v{wanted['signature_version']}" if kind == "cases" else "")
                + f". Re-index it with `{REINDEX_COMMAND}`, or set [memory] embedding back."
            )

    def _retry_missing(self, kind: Kind, action: Callable[[], T]) -> T:
        """Run ``action``; if the collection vanished (deleted on a server), create it again once."""
        try:
            return action()
        except STORE_ERRORS as exc:
            if "not found" not in str(exc).lower() and "doesn't exist" not in str(exc).lower():
                raise StoreError(f"the store in {self.where} failed: {type(exc).__name__}: {exc}") from None
            self._throttle.warning(f"missing-{kind}", "collection %s is missing in %s; creating it again",
                                   self.collection(kind), self.where)
        try:
            self._create(kind, self._wanted_metadata(kind))
            self._bm25[self.collection(kind)] = Bm25Index()
            return action()
        except STORE_ERRORS as exc:
            raise StoreError(f"the store in {self.where} failed: {type(exc).__name__}: {exc}") from None

    def _load_bm25(self, kind: Kind) -> None:
        index = Bm25Index()
        for record in self.scroll(kind):
            index.add(str(record.id), str((record.payload or {}).get("_document", "")), _fields(record.payload or {}))
        self._bm25[self.collection(kind)] = index

    # --- reading and writing -----------------------------------------------------------------------------

    def scroll(self, kind: Kind, filters: Mapping[str, str] | None = None) -> Iterator[qm.Record]:
        offset: Any = None
        while True:
            def page(offset: Any = offset) -> tuple[list[qm.Record], Any]:
                return self.client.scroll(self.collection(kind), scroll_filter=_filter(filters or {}), limit=_BATCH,
                                          offset=offset, with_payload=True)
            records, offset = self._retry_missing(kind, page)
            yield from records
            if offset is None:
                return

    def count(self, kind: Kind) -> int:
        return self._retry_missing(kind, lambda: self.client.count(self.collection(kind), exact=True).count)

    def get(self, kind: Kind, ids: Sequence[str]) -> dict[str, dict[str, Any]]:
        if not ids:
            return {}
        records = self._retry_missing(
            kind, lambda: self.client.retrieve(self.collection(kind), ids=list(ids), with_payload=True))
        return {str(r.id): dict(r.payload or {}) for r in records}

    def _embed(self, texts: Sequence[str]) -> list[list[float]] | None:
        if self.embedder is None or not texts:
            return None
        try:
            return self.embedder.documents(texts)
        except EmbeddingError as exc:
            # Stored all the same: nothing confirmed waits on the embedding model; `reindex` fills it in.
            self._throttle.warning("embed-store", "stored without a dense embedding: %s", exc)
            return None

    def _points(self, items: Sequence[_Item]) -> list[qm.PointStruct]:
        dense = self._embed([dense_text for _, _, _, dense_text, _ in items])
        points = []
        for i, (pid, payload, document, _dense_text, signature) in enumerate(items):
            vector: dict[str, Any] = {}
            indices, values = sparse_terms(document)
            if indices:
                vector[LEXICAL] = qm.SparseVector(indices=indices, values=values)
            if signature is not None:
                vector[SIGNATURE] = signature
            if dense is not None:
                vector[DENSE] = dense[i]
            body = {**payload, "_document": document, "embedded": dense is not None}
            points.append(qm.PointStruct(id=pid, vector=vector, payload=body))
        return points

    def _upsert(self, kind: Kind, points: list[qm.PointStruct]) -> None:
        name = self.collection(kind)
        self._retry_missing(kind, lambda: self.client.upsert(name, points=points, wait=True))
        index = self._bm25.get(name)
        if index is not None:
            for p in points:
                payload = p.payload or {}
                index.add(str(p.id), str(payload["_document"]), _fields(payload))

    def upsert_cases(self, cases: Sequence[Case]) -> None:
        for start in range(0, len(cases), _BATCH):
            batch = cases[start:start + _BATCH]
            self._upsert("cases", self._points([(c.id, c.payload, c.document, c.lesson, c.signature) for c in batch]))

    def upsert_chunks(self, chunks: Sequence[Chunk]) -> None:
        for start in range(0, len(chunks), _BATCH):
            batch = chunks[start:start + _BATCH]
            self._upsert("knowledge", self._points([(c.id, c.payload, c.text, c.text, None) for c in batch]))

    def delete(self, kind: Kind, ids: Sequence[str]) -> None:
        name = self.collection(kind)
        self._retry_missing(kind, lambda: self.client.delete(
            name, points_selector=qm.PointIdsList(points=list(ids)), wait=True))
        index = self._bm25.get(name)
        if index is not None:
            for i in ids:
                index.remove(i)

    def delete_where(self, kind: Kind, key: str, value: str) -> None:
        ids = [str(r.id) for r in self.scroll(kind, {key: value})]
        if ids:
            self.delete(kind, ids)

    # --- searching ---------------------------------------------------------------------------------------

    def _query(self, kind: Kind, query: Any, using: str, limit: int, filters: Mapping[str, str]) -> _Ranking:
        name = self.collection(kind)
        # Only the label: a whole payload is deep-copied in local mode, and most candidates are not kept.
        response = self._retry_missing(kind, lambda: self.client.query_points(
            name, query=query, using=using, limit=limit, query_filter=_filter(filters), with_payload=["label"]))
        return [(str(p.id), str((p.payload or {}).get("label", ""))) for p in response.points]

    def _lexical(self, kind: Kind, text: str, limit: int, filters: Mapping[str, str]) -> _Ranking:
        index = self._bm25.get(self.collection(kind))
        if index is not None:
            return [(doc_id, index.field(doc_id, "label")) for doc_id, _ in index.search(text, limit, filters)]
        indices, values = sparse_terms(text)
        if not indices:
            return []
        query = qm.SparseVector(indices=indices, values=[1.0] * len(values))
        return self._query(kind, query, LEXICAL, limit, filters)

    def _dense(self, kind: Kind, text: str, limit: int, filters: Mapping[str, str]) -> _Ranking:
        if self.embedder is None or not text:
            return []
        try:
            vector = self.embedder.query(text)
        except EmbeddingError as exc:
            self._throttle.warning("embed-query", "searching without the dense evidence: %s", exc)
            return []
        return self._query(kind, vector, DENSE, limit, filters)

    def search(self, kind: Kind, *, text: str, signature: list[float] | None, k: int,
               filters: Mapping[str, str] | None = None, only: tuple[str, ...] | None = None) -> list[SearchHit]:
        """The ``k`` best hits by weighted reciprocal rank fusion of every kind of evidence the query allows.

        ``only`` keeps some kinds of evidence (``signature``, ``dense``, ``lexical``), for measuring each.
        """
        filters = filters or {}
        check_filters(filters)
        n = max(self.settings.candidates, k)
        rankings: dict[str, _Ranking] = {}
        if kind == "cases" and signature is not None:
            rankings["signature"] = self._query("cases", signature, SIGNATURE, n, filters)
        if text:
            rankings["dense"] = self._dense(kind, text, n, filters)
            rankings["lexical"] = self._lexical(kind, text, n, filters)
        rankings = {name: r for name, r in rankings.items() if r and (only is None or name in only)}
        label_of = {doc_id: label for ranking in rankings.values() for doc_id, label in ranking}
        ranked_ids = {name: [doc_id for doc_id, _ in r] for name, r in rankings.items()}
        weights = msgspec.structs.asdict(self.settings.weights)
        fused = rrf(ranked_ids.values(), k=self.settings.rrf_k, weights=[weights[name] for name in ranked_ids])
        # With a cap per root cause, the next cause further down the fused list takes the place.
        per_label = self.settings.per_label if kind == "cases" else 0
        chosen: list[tuple[str, float]] = []
        taken: dict[str, int] = {}
        for doc_id, score in fused:
            label = label_of[doc_id]
            if per_label and taken.get(label, 0) >= per_label:
                continue
            taken[label] = taken.get(label, 0) + 1
            chosen.append((doc_id, score))
            if len(chosen) >= k:
                break
        payloads = self.get(kind, [doc_id for doc_id, _ in chosen])
        hits: list[SearchHit] = []
        for doc_id, score in chosen:
            payload = payloads.get(doc_id)
            if payload is None:
                continue  # deleted between ranking and fetching
            payload.pop("_document", None)
            payload["evidence"] = {name: ids.index(doc_id) + 1 for name, ids in ranked_ids.items() if doc_id in ids}
            hits.append(SearchHit(id=doc_id, score=score, payload=payload))
        return hits

    # --- re-indexing ---------------------------------------------------------------------------------------

    def rebuild(self, kind: Kind, on_progress: Callable[[int, int], None] | None = None) -> int:
        """Recreate a collection with the configured embedding, from its own stored payloads."""
        records = [(str(r.id), dict(r.payload or {})) for r in self.scroll(kind)]
        name = self.collection(kind)
        self.client.delete_collection(name)
        self._create(kind, self._wanted_metadata(kind))
        if name in self._bm25:
            self._bm25[name] = Bm25Index()
        done = 0
        for start in range(0, len(records), _BATCH):
            batch = records[start:start + _BATCH]
            if kind == "cases":
                self.upsert_cases([case_from_payload(strip_internal(p)) for _, p in batch])
            else:
                self.upsert_chunks([Chunk(pid, str(p.get("_document", p.get("text", ""))), strip_internal(p))
                                    for pid, p in batch])
            done += len(batch)
            if on_progress:
                on_progress(done, len(records))
        return done


def strip_internal(payload: Mapping[str, Any]) -> dict[str, Any]:
    """A payload as distilled, without what the store adds for itself."""
    return {k: v for k, v in payload.items() if k not in ("_document", "embedded", "evidence", "signature_text")}
