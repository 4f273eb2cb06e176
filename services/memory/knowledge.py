"""The knowledge collection's documents: Markdown and text files cut into chunks that keep their sources.

A chunk holds the document's title and the section it came from, so that Agent B can show where a fact
stands. A note's sources are the items under a heading named Sources or References; a note may name the
fault classes it covers in a comment line ``<!-- labels: a, b -->``.
"""

import logging
import re
from collections.abc import Iterator
from dataclasses import dataclass
from importlib.resources import files
from pathlib import Path

from aura.services.memory.store import Chunk, Store, point_id

log = logging.getLogger("aura.memory.knowledge")

SUFFIXES = (".md", ".markdown", ".txt")
_HEADING = re.compile(r"^(#{1,6})\s+(.*?)\s*#*\s*$")
_LABELS = re.compile(r"<!--\s*labels:\s*(.*?)\s*-->", re.IGNORECASE)
_SOURCES = ("sources", "references", "source")


def starter_corpus() -> Path:
    """The BlueROV2 / ArduSub troubleshooting notes that ship with AURA."""
    return Path(str(files("aura.services.memory") / "data" / "knowledge"))


@dataclass(frozen=True)
class Section:
    heading: str
    text: str


def _sections(text: str, title: str) -> tuple[str, list[Section], list[str]]:
    sections: list[Section] = []
    sources: list[str] = []
    heading = ""
    lines: list[str] = []
    in_sources = False
    found_title = ""

    def flush() -> None:
        body = "\n".join(lines).strip()
        if body and not in_sources:
            sections.append(Section(heading, body))

    for line in text.splitlines():
        match = _HEADING.match(line)
        if match:
            flush()
            lines = []
            level, name = len(match.group(1)), match.group(2)
            if level == 1 and not found_title:
                found_title = name
                heading = ""
                in_sources = False
                continue
            heading = name
            in_sources = name.strip().lower().rstrip(":") in _SOURCES
            continue
        if in_sources:
            item = line.strip().lstrip("-*").strip()
            if item:
                sources.append(item)
            continue
        lines.append(line)
    flush()
    return found_title or title, sections, sources


def _pieces(text: str, limit: int) -> Iterator[str]:
    """Paragraphs packed up to ``limit`` characters; an overlong paragraph is cut at sentence ends."""
    paragraphs = [p.strip() for p in re.split(r"\n\s*\n", _LABELS.sub("", text)) if p.strip()]
    current = ""
    for para in paragraphs:
        parts = [para] if len(para) <= limit else re.split(r"(?<=[.!?])\s+", para)
        for whole in parts:
            part = whole
            while len(part) > limit:
                yield part[:limit]
                part = part[limit:]
            if current and len(current) + len(part) + 2 > limit:
                yield current
                current = ""
            current = f"{current}\n\n{part}" if current else part
    if current:
        yield current


def chunk_document(text: str, source: str, chunk_chars: int) -> list[Chunk]:
    stem = Path(source).stem.replace("_", " ").replace("-", " ")
    labels_match = _LABELS.search(text)
    labels = [x.strip() for x in labels_match.group(1).split(",") if x.strip()] if labels_match else []
    title, sections, sources = _sections(text, stem)
    chunks: list[Chunk] = []
    for section in sections:
        for piece in _pieces(section.text, chunk_chars):
            n = len(chunks)
            head = f"{title} — {section.heading}" if section.heading else title
            chunks.append(Chunk(
                id=point_id(f"aura-knowledge:{source}#{n}"),
                text=f"{head}\n{piece}",
                payload={"source": source, "title": title, "section": section.heading, "chunk": n,
                         "text": piece, "sources": sources, "labels": labels},
            ))
    return chunks


def documents(folder: Path) -> list[Path]:
    if folder.is_file():
        return [folder]
    return sorted(p for p in folder.rglob("*") if p.is_file() and p.suffix.lower() in SUFFIXES)


def index_path(store: Store, path: Path, chunk_chars: int) -> tuple[int, int]:
    """Index every Markdown or text file under ``path``; a file indexed before is replaced. (files, chunks)"""
    if not path.exists():
        raise FileNotFoundError(f"{path} does not exist")
    base = path if path.is_dir() else path.parent
    n_files = n_chunks = 0
    for doc in documents(path):
        source = f"{base.name}/{doc.relative_to(base).as_posix()}"
        try:
            text = doc.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            log.warning("skipped %s: %s", doc, exc)
            continue
        chunks = chunk_document(text, source, chunk_chars)
        store.delete_where("knowledge", "source", source)
        store.upsert_chunks(chunks)
        n_files += 1
        n_chunks += len(chunks)
    return n_files, n_chunks
