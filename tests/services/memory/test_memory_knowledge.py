"""The knowledge collection: chunking, the starter corpus, indexing a user's folder."""

import re
from pathlib import Path

from aura.common.schemas import SearchQuery
from aura.common.taxonomy import load_taxonomy
from aura.services.memory.core import Memory
from aura.services.memory.knowledge import chunk_document, documents, index_path, starter_corpus

NOTE = """# Pump notes

<!-- labels: thruster_failure -->

Intro paragraph about pumps.

## Priming

Prime the pump before use. """ + "Long sentence about priming. " * 60 + """

## Sources

- Manual p.3
- BR t/1
"""


def test_chunks_keep_title_section_sources_and_labels() -> None:
    chunks = chunk_document(NOTE, "docs/pump.md", chunk_chars=400)
    assert len(chunks) >= 3
    assert all(c.payload["title"] == "Pump notes" for c in chunks)
    assert all(c.payload["sources"] == ["Manual p.3", "BR t/1"] for c in chunks)
    assert all(c.payload["labels"] == ["thruster_failure"] for c in chunks)
    assert {c.payload["section"] for c in chunks} == {"", "Priming"}
    assert all(len(c.payload["text"]) <= 400 for c in chunks)
    assert not any("Manual p.3" in c.text for c in chunks)  # sources travel as metadata, not as text
    assert len({c.id for c in chunks}) == len(chunks)


def test_the_starter_corpus_covers_every_fault_class_and_cites_sources() -> None:
    notes = documents(starter_corpus())
    covered: set[str] = set()
    for note in notes:
        text = note.read_text()
        chunks = chunk_document(text, note.name, 1200)
        assert chunks, note
        assert chunks[0].payload["sources"], f"{note.name} cites no sources"
        match = re.search(r"<!-- labels: (.*?) -->", text)
        if match:
            covered.update(x.strip() for x in match.group(1).split(","))
    assert set(load_taxonomy().labels) <= covered


def test_indexing_a_folder_replaces_documents_indexed_before(memory: Memory, tmp_path: Path) -> None:
    folder = tmp_path / "mydocs"
    folder.mkdir()
    (folder / "a.md").write_text("# Winch\n\nThe winch brake slips when wet.\n")
    (folder / "b.txt").write_text("Sonar ghosting near the hull.\n")
    (folder / "skip.pdf").write_bytes(b"%PDF-1.4")
    assert memory.store is not None
    assert index_path(memory.store, folder, 1200) == (2, 2)
    (folder / "a.md").write_text("# Winch\n\nThe winch clutch wears out.\n")
    assert index_path(memory.store, folder, 1200) == (2, 2)
    assert memory.store.count("knowledge") == 2
    hits = memory.search("knowledge", SearchQuery(text="winch clutch", k=1)).hits
    assert hits[0].payload["source"] == "mydocs/a.md"
    assert "clutch" in hits[0].payload["text"]
    assert not memory.search("knowledge", SearchQuery(text="brake slips", k=1, filters={"source": "mydocs/a.md"})).hits


def test_an_anomaly_query_finds_the_note_on_its_fault(memory: Memory, make_diagnosis) -> None:
    assert memory.store is not None
    index_path(memory.store, starter_corpus(), 1200)
    anomaly = make_diagnosis("magnetic_interference").anomaly
    hits = memory.search("knowledge", SearchQuery(anomaly=anomaly, k=3)).hits
    assert any(h.payload["source"].endswith("magnetic_interference.md") for h in hits)
