"""Memory's logic, payloads in and payloads out: diagnoses become archived sessions and cases, queries hits.

No Zenoh here: ``service.py`` moves these payloads on and off the bus. A store that cannot be opened
(locked by another process, corrupt, a server down) leaves memory running: searches answer with the error,
diagnoses are not acknowledged as stored (agent_b sends them again), and the store is tried again.
"""

import logging
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import msgspec

from aura.common.logs import Throttled
from aura.common.schemas import (
    RESERVED_LABELS,
    Diagnosis,
    DiagnosisAck,
    LabelModel,
    PayloadError,
    SearchQuery,
    SearchResult,
    inflated,
)
from aura.common.taxonomy import load_taxonomy
from aura.reasoning.label_models import Example, example_from_payload, fit, latest, prepare, window_problems
from aura.services.memory.archive import Archive, ArchiveError, Labels, SessionRecord
from aura.services.memory.config import MemorySettings
from aura.services.memory.distill import case_from_payload, distil, verdict
from aura.services.memory.embed import Embedder, make_embedder
from aura.services.memory.knowledge import index_path, starter_corpus
from aura.services.memory.signature import signature_of
from aura.services.memory.store import EmbeddingMismatchError, Kind, QueryError, Store, StoreError

log = logging.getLogger("aura.memory")


class _Who(msgspec.Struct):
    """Just whose an unreadable diagnosis is, to tell its sender; the rest is not even looked at."""

    session: str | None = None
    vehicle: str | None = None


_who = msgspec.msgpack.Decoder(_Who)


class Memory:
    def __init__(self, settings: MemorySettings,
                 embedder_factory: Callable[[MemorySettings], Embedder | None] = make_embedder) -> None:
        self.settings = settings
        self.data_dir = Path(settings.data_dir)
        self.archive = Archive(self.data_dir / "sessions")
        self.labels = Labels(self.data_dir / "labels.json")
        self.embedder = embedder_factory(settings)
        self.store: Store | None = None
        self.store_error: str | None = "not opened yet"
        self._throttle = Throttled(log)
        self._last_attempt = -math.inf
        # What each stored case teaches (by case id, with when it was confirmed), read once when the store opens
        # and added to as cases come: reading them all again per fit took seconds on a large memory.
        self._examples: dict[str, tuple[float, Example]] = {}
        self._models: list[LabelModel] | None = None  # fitted on the cases' examples; None: to be fitted again

    # --- the store's life ----------------------------------------------------------------------------

    def open(self) -> bool:
        """Open the store (True), or remember why it cannot be opened (False). A mismatch is raised."""
        if self.store is not None:
            return True
        try:
            store = Store.open(self.settings, self.embedder)
        except EmbeddingMismatchError:
            raise
        except StoreError as exc:
            if self.store_error != str(exc):
                log.error("%s", exc)
            self.store_error = str(exc)
            return False
        self.store, self.store_error = store, None
        prepare()  # the fit's numerics imported now, not in the first search after a case, which has a deadline
        self._read_examples(store)
        log.info("memory store open in %s: %d cases, %d knowledge chunks, lexical %s, embedding %s",
                 store.where, store.count("cases"), store.count("knowledge"), store.lexical,
                 self.embedder.name if self.embedder else "none")
        self._auto_index(store)
        return True

    def _reopen(self) -> bool:
        """Try the store again, at most once per ``retry_s``: a storm of queries must not hammer it."""
        now = time.monotonic()
        if now - self._last_attempt < self.settings.retry_s:
            return False
        self._last_attempt = now
        return self.open()

    def _auto_index(self, store: Store) -> None:
        if not self.settings.auto_index or store.count("knowledge") > 0:
            return
        corpus = Path(self.settings.corpus) if self.settings.corpus else starter_corpus()
        try:
            files, chunks = index_path(store, corpus, self.settings.chunk_chars)
        except (OSError, StoreError) as exc:
            log.error("could not index the knowledge corpus %s: %s", corpus, exc)
            return
        log.info("indexed the knowledge corpus %s into an empty collection: %d files, %d chunks",
                 corpus, files, chunks)

    def close(self) -> None:
        if self.store is not None:
            self.store.close()
            self.store = None
            self.store_error = "closed"

    def _fail(self, exc: StoreError) -> None:
        """A store error mid-run: keep the store if it still answers, else reopen on the next tick."""
        self._throttle.warning("store", "memory store failed: %s", exc)

    # --- diagnoses -------------------------------------------------------------------------------------

    def on_diagnosis(self, diagnosis: Diagnosis) -> DiagnosisAck:
        """Archive the session and distil it; the acknowledgement says whether it is durably stored."""
        status, note = verdict(diagnosis)
        case = distil(diagnosis)
        cid = case.id if case else None

        def ack(stored: bool, error: str | None = None) -> DiagnosisAck:
            return DiagnosisAck(vehicle=diagnosis.vehicle, t=diagnosis.t, session=diagnosis.session,
                                case_id=cid, stored=stored, error=error)

        previous_plot: str | None = None
        try:
            previous = self.archive.read(diagnosis.session)
            previous_plot = previous.plot_png if previous else None
        except ArchiveError as exc:
            log.warning("replacing an unreadable session record: %s", exc)
        record = SessionRecord(session=diagnosis.session, vehicle=diagnosis.vehicle, t=diagnosis.t, status=status,
                               note=note, case_id=cid, plot_png=previous_plot, diagnosis=diagnosis)
        try:
            self.archive.write(record)
        except ArchiveError as exc:
            log.error("%s", exc)
            return ack(False, str(exc))
        if case is None:
            log.info("session %s archived, not distilled: %s", diagnosis.session, note)
            return ack(True)
        if self.store is None and not self._reopen():
            return ack(False, f"memory store unavailable: {self.store_error}")
        assert self.store is not None
        cause = diagnosis.root_cause
        assert cause is not None
        learned = cause.label not in load_taxonomy().faults and cause.label not in RESERVED_LABELS
        description = cause.description or cause.text
        if learned:  # a cause the taxonomy did not know: its description is matched like the lesson
            case = case_from_payload({**case.payload, "new_label": True, "label_description": description})
        try:
            if learned and self.labels.add(cause.label, description, diagnosis.session, diagnosis.t):
                log.info("learned a new cause %r: %s", cause.label, description)
            self.store.upsert_cases([case])
            self._learn(case.payload)
        except StoreError as exc:
            self._fail(exc)
            return ack(False, str(exc))
        except ArchiveError as exc:
            log.error("%s", exc)
            return ack(False, str(exc))
        log.info("session %s distilled into case %s (%s)", diagnosis.session, case.id, cause.label)
        return ack(True)

    def needs_plot(self, session: str) -> bool:
        """Whether an archived session still lacks its residual picture."""
        try:
            record = self.archive.read(session)
        except ArchiveError:
            return False
        return record is not None and not record.plot_png

    def render_plot(self, diagnosis: Diagnosis) -> str | None:
        """Draw a session's residual picture beside its record; its file name, or None if it cannot be drawn.

        Writes the picture only, never the record, so that the service can draw on a thread of its own
        (matplotlib takes a good part of a second) and record the name on its loop with ``set_plot``.
        """
        from aura.common.plots import PlotsUnavailableError, render_anomaly

        path = self.archive.path(diagnosis.session).with_suffix(".png")
        try:
            render_anomaly(diagnosis.anomaly, path)
        # a picture is a help, never a reason to lose the record
        except (OSError, ValueError, PlotsUnavailableError) as exc:
            self._throttle.warning("plot", "no residual picture for session %s: %s", diagnosis.session, exc)
            return None
        return path.name

    def set_plot(self, session: str, plot_png: str) -> bool:
        """Record where a session's residual plot is (relative to the archive folder); False if unknown."""
        record = self.archive.read(session)
        if record is None:
            return False
        record.plot_png = plot_png
        self.archive.write(record)
        return True

    def ack_for_unreadable(self, data: bytes, error: str) -> DiagnosisAck | None:
        """A negative acknowledgement for a diagnosis that cannot be read, when its session id can."""
        try:
            who = _who.decode(inflated(data))
        except (msgspec.DecodeError, msgspec.ValidationError, RecursionError, PayloadError):  # no map, or too deep
            return None
        if not who.session:
            return None
        return DiagnosisAck(vehicle=who.vehicle[:200] if who.vehicle else "rov1", session=who.session[:200],
                            stored=False, error=error[:500])

    # --- searches --------------------------------------------------------------------------------------

    def search(self, kind: Kind, query: SearchQuery) -> SearchResult:
        started = time.perf_counter()

        def result(hits: list[Any], error: str | None = None) -> SearchResult:
            return SearchResult(vehicle=query.vehicle, t=query.t, hits=hits, error=error,
                                elapsed_ms=(time.perf_counter() - started) * 1000.0)

        if self.store is None and not self._reopen():
            return result([], f"memory store unavailable: {self.store_error}")
        assert self.store is not None
        signature = None
        words = [query.text or ""]
        if query.anomaly is not None:
            sig = signature_of(query.anomaly)
            if sig.skipped:
                self._throttle.warning("nonfinite", "query anomaly %s: %d non-finite values left out",
                                       query.anomaly.id, sig.skipped)
            signature = sig.vector if kind == "cases" else None
            words.append(sig.text)
        text = " ".join(w for w in words if w)
        try:
            hits = self.store.search(kind, text=text, signature=signature, k=query.k, filters=query.filters)
            models = self.models() if kind == "cases" else []
        except QueryError as exc:
            return result([], str(exc))
        except StoreError as exc:
            self._fail(exc)
            return result([], str(exc))
        out = result(hits)
        out.models = models
        return out

    def models(self) -> list[LabelModel]:
        """What the confirmed cases teach of each cause (at most ``PER_CAUSE`` of each, the latest)."""
        if self._models is None:
            self._models = fit(latest(self._examples.values()), load_taxonomy())
        return self._models

    def _read_examples(self, store: Store) -> None:
        self._examples.clear()
        problems = [p for p in (self._learn(dict(r.payload or {}), fit_now=False) for r in store.scroll("cases")) if p]
        if problems:
            self._throttle.warning("unlearnable", "%d case(s) teach no cause model, kept all the same (%s)",
                                   len(problems), "; ".join(problems[:3]))
        self._models = None
        self.models()  # fitted now, not in the first search, which has Agent A's deadline

    def _learn(self, payload: dict[str, Any], *, fit_now: bool = True) -> str | None:
        """Take a stored case into the cause models (refitted now, before the next search needs them); why it
        teaches nothing if it cannot be read."""
        example = example_from_payload(payload)
        if not isinstance(example, Example):
            return example
        for problem in window_problems(payload):
            self._throttle.warning("window_cues", "%s (the case teaches the rest)", problem)
        t = payload.get("t")
        dated = (float(t) if isinstance(t, (int, float)) else 0.0, example)
        case = str(payload.get("case_id"))
        if self._examples.get(case) == dated:
            return None  # the same case delivered again: nothing to refit, and the next search is not kept waiting
        self._examples[case] = dated
        if fit_now:
            self._models = None
            self.models()
        return None
