"""`aura memory` (the bare command serves; its sub-commands manage cases) and `aura knowledge`.

The management commands open the store themselves. In qdrant's local mode only one process may hold the
store's folder, so they ask you to stop a running `aura memory` first (a Qdrant server has no such limit).
"""

import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from aura.common.cli import ConfigOption, Session, session_options

if TYPE_CHECKING:
    from aura.services.memory.core import Memory
    from aura.services.memory.store import Store

app = typer.Typer(help="Experiential memory: operator-confirmed cases, the knowledge corpus, the session archive.")
knowledge_app = typer.Typer(help="The knowledge collection Agent B grounds itself in.", no_args_is_help=True)

DataDirOption = Annotated[Path | None, typer.Option("--data-dir", show_default="aura-data/memory",
                                                    help="Memory's data directory (local mode).")]
UrlOption = Annotated[str | None, typer.Option("--url", help="A Qdrant server instead of local mode.")]
EmbeddingOption = Annotated[str | None, typer.Option("--embedding", show_default="none", help="none, ollama or local.")]
JsonOption = Annotated[bool, typer.Option("--json", help="One JSON object per line.")]


def _memory(config: Path | None, data_dir: Path | None, url: str | None, embedding: str | None,
            *, auto_index: bool | None = None) -> "Memory":
    from aura.common.config import ConfigError, load_section
    from aura.services.memory.config import MemorySettings
    from aura.services.memory.core import Memory
    from aura.services.memory.embed import EmbeddingError

    try:
        settings = load_section("memory", MemorySettings, file=config, overrides={
            "data_dir": str(data_dir) if data_dir else None, "url": url, "embedding": embedding,
            "auto_index": auto_index})
        return Memory(settings)
    except (ConfigError, EmbeddingError, OSError) as exc:
        typer.echo(f"aura memory: {exc}", err=True)
        raise typer.Exit(2) from None


def _open(memory: "Memory") -> "Store":
    from aura.services.memory.store import EmbeddingMismatchError

    try:
        opened = memory.open()
    except EmbeddingMismatchError as exc:
        typer.echo(f"aura memory: {exc}", err=True)
        raise typer.Exit(2) from None
    if not opened or memory.store is None:
        typer.echo(f"aura memory: {memory.store_error}", err=True)
        raise typer.Exit(1)
    return memory.store


@app.callback(invoke_without_command=True)
@session_options
def main(
    ctx: typer.Context,
    data_dir: DataDirOption = None,
    url: UrlOption = None,
    embedding: EmbeddingOption = None,
    *,
    session: Session,
) -> None:
    """Serve: distil confirmed diagnoses, answer <root>/memory/search and <root>/knowledge/search."""
    if ctx.invoked_subcommand is not None:
        return
    from aura.common.cli import exit_on
    from aura.common.logs import setup_logging
    from aura.common.service import shutdown_on_signals
    from aura.services.memory.service import serve
    from aura.services.memory.store import EmbeddingMismatchError

    setup_logging(session.log_level)
    memory = _memory(session.config, data_dir, url, embedding)
    bus = session.bus("aura memory")
    with shutdown_on_signals() as stop, exit_on("aura memory", EmbeddingMismatchError):
        serve(memory, bus, stop)


def _resolve(store: "Store", which: str) -> list[tuple[str, dict[str, Any]]]:
    """Cases named by id or by session id."""
    import uuid

    try:
        uuid.UUID(which)
    except ValueError:
        return [(str(r.id), dict(r.payload or {})) for r in store.scroll("cases", {"session": which})]
    return list(store.get("cases", [which]).items())


@app.command("list")
def list_cases(  # noqa: PLR0917 (a typer command: one parameter per option)
    label: Annotated[str | None, typer.Option(help="Only cases of this root cause.")] = None,
    vehicle: Annotated[str | None, typer.Option(help="Only cases of this vehicle.")] = None,
    as_json: JsonOption = False,
    data_dir: DataDirOption = None, url: UrlOption = None, embedding: EmbeddingOption = None,
    config: ConfigOption = None,
) -> None:
    """The stored cases, oldest first."""
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    from aura.services.memory.store import strip_internal

    memory = _memory(config, data_dir, url, embedding, auto_index=False)
    store = _open(memory)
    filters = {k: v for k, v in (("label", label), ("vehicle", vehicle)) if v}
    rows = sorted((dict(r.payload or {}) for r in store.scroll("cases", filters)),
                  key=lambda p: (float(p.get("t", 0.0)), str(p.get("case_id"))))
    memory.close()
    from aura.common.text import json_printable, printable

    if as_json:
        for payload in rows:
            typer.echo(json_printable(json.dumps(strip_internal(payload), sort_keys=True, ensure_ascii=False)))
        return

    def cell(value: object) -> str:
        return escape(printable(value, newlines=False))

    table = Table("case", "session", "vehicle", "label", "t", "lesson")
    for p in rows:
        lesson = str(p.get("lesson", ""))
        table.add_row(cell(str(p.get("case_id", ""))[:8]), cell(p.get("session")), cell(p.get("vehicle")),
                      cell(p.get("label")), f"{float(p.get('t', 0.0)):.1f}",
                      cell(lesson if len(lesson) <= 60 else lesson[:57] + "..."))
    Console().print(table)
    Console().print(f"{len(rows)} cases")


def _named_cases(memory: "Memory", which: str) -> tuple["Store", list[tuple[str, dict[str, Any]]]]:
    """The open store and the cases ``which`` names; a clear error and exit 1 when it names none."""
    store = _open(memory)
    found = _resolve(store, which)
    if not found:
        memory.close()
        typer.echo(f"aura memory: no case {which!r}", err=True)
        raise typer.Exit(1)
    return store, found


@app.command("show")
def show(
    which: Annotated[str, typer.Argument(help="A case id or a session id.")],
    data_dir: DataDirOption = None, url: UrlOption = None, embedding: EmbeddingOption = None,
    config: ConfigOption = None,
) -> None:
    """One case in full, and where its session's archive file is."""
    from aura.common.text import json_printable
    from aura.services.memory.store import strip_internal

    memory = _memory(config, data_dir, url, embedding, auto_index=False)
    _, found = _named_cases(memory, which)
    memory.close()
    for _, payload in found:
        out = strip_internal(payload)
        archive = memory.archive.path(str(payload.get("session", "")))
        out["archive_file"] = str(archive) if archive.exists() else None
        typer.echo(json_printable(json.dumps(out, indent=2, sort_keys=True, ensure_ascii=False)))


@app.command("export")
def export(
    path: Annotated[Path | None, typer.Argument(help="A JSON Lines file; standard output if omitted.")] = None,
    data_dir: DataDirOption = None, url: UrlOption = None, embedding: EmbeddingOption = None,
    config: ConfigOption = None,
) -> None:
    """Every case as JSON Lines ({"id", "payload"} per line, by id): `import` reads it back exactly."""
    from aura.services.memory.archive import write_atomic
    from aura.services.memory.store import strip_internal
    from aura.services.memory.transfer import export_line

    memory = _memory(config, data_dir, url, embedding, auto_index=False)
    store = _open(memory)
    records = sorted((str(r.id), strip_internal(r.payload or {})) for r in store.scroll("cases"))
    memory.close()
    lines = [export_line(pid, payload) for pid, payload in records]
    text = "".join(line + "\n" for line in lines)
    if path is None:
        sys.stdout.write(text)
        return
    write_atomic(path, text.encode())
    typer.echo(f"exported {len(lines)} cases to {path}", err=True)


@app.command("import")
def import_cases(
    path: Annotated[Path, typer.Argument(help="A JSON Lines file written by `aura memory export`.")],
    data_dir: DataDirOption = None, url: UrlOption = None, embedding: EmbeddingOption = None,
    config: ConfigOption = None,
) -> None:
    """Add the cases of an export (a case already stored is replaced); bad lines are reported and skipped."""
    from aura.services.memory.transfer import read_cases

    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        typer.echo(f"aura memory: cannot read {path}: {exc}", err=True)
        raise typer.Exit(1) from None
    cases, problems = read_cases(text)
    for problem in problems:
        typer.echo(f"aura memory: {path}:{problem}", err=True)
    memory = _memory(config, data_dir, url, embedding, auto_index=False)
    store = _open(memory)
    from aura.services.memory.store import StoreError

    try:
        for case in cases:
            if case.payload.get("new_label") and case.payload.get("label_description"):
                memory.labels.add(str(case.payload["label"]), str(case.payload["label_description"]),
                                  str(case.payload.get("session", "")), float(case.payload.get("t", 0.0)))
        store.upsert_cases(cases)
    except (StoreError, OSError) as exc:
        typer.echo(f"aura memory: import stopped: {exc}", err=True)
        raise typer.Exit(1) from None
    finally:
        memory.close()
    typer.echo(f"imported {len(cases)} cases from {path}" + (f"; skipped {len(problems)} lines" if problems else ""))
    if problems:
        raise typer.Exit(1)


@app.command("forget")
def forget(  # noqa: PLR0917 (a typer command: one parameter per option)
    which: Annotated[str, typer.Argument(help="A case id or a session id.")],
    yes: Annotated[bool, typer.Option("--yes", "-y", help="Do not ask.")] = False,
    data_dir: DataDirOption = None, url: UrlOption = None, embedding: EmbeddingOption = None,
    config: ConfigOption = None,
) -> None:
    """Remove a case from retrieval (its session archive file stays)."""
    memory = _memory(config, data_dir, url, embedding, auto_index=False)
    store, found = _named_cases(memory, which)
    ids = [pid for pid, _ in found]
    if not yes and not typer.confirm(f"forget {len(ids)} case(s) {', '.join(ids)}?"):
        memory.close()
        raise typer.Exit(1)
    store.delete("cases", ids)
    memory.close()
    typer.echo(f"forgot {len(ids)} case(s)")


@app.command("reindex")
def reindex(
    data_dir: DataDirOption = None, url: UrlOption = None, embedding: EmbeddingOption = None,
    config: ConfigOption = None,
) -> None:
    """Rebuild both collections with the configured embedding, from what they store (a backup is kept)."""
    from rich.progress import Progress, TaskID

    from aura.services.memory.archive import write_atomic
    from aura.services.memory.store import Kind, Store, StoreError, strip_internal
    from aura.services.memory.transfer import export_line

    memory = _memory(config, data_dir, url, embedding, auto_index=False)
    try:
        store = Store.open(memory.settings, memory.embedder, check=False)
    except StoreError as exc:
        typer.echo(f"aura memory: {exc}", err=True)
        raise typer.Exit(1) from None
    try:
        backup = memory.data_dir / "reindex-backup.jsonl"
        records = sorted((str(r.id), strip_internal(r.payload or {})) for r in store.scroll("cases"))
        write_atomic(backup, "".join(export_line(i, p) + "\n" for i, p in records).encode())
        kinds: tuple[Kind, ...] = ("cases", "knowledge")
        with Progress() as progress:
            for kind in kinds:
                task = progress.add_task(f"re-indexing {kind}", total=None)

                def advance(done: int, total: int, task: TaskID = task) -> None:
                    progress.update(task, completed=done, total=total)

                store.rebuild(kind, advance)
        backup.unlink()
    except (StoreError, OSError) as exc:
        typer.echo(f"aura memory: re-index stopped: {exc} (the cases are kept in {backup}; "
                   "`aura memory import` restores them)", err=True)
        raise typer.Exit(1) from None
    finally:
        store.close()
    typer.echo(f"re-indexed {len(records)} cases with embedding {memory.settings.embedding}")


@app.command("labels")
def labels(data_dir: DataDirOption = None, config: ConfigOption = None) -> None:
    """Causes operators confirmed that the shipped taxonomy did not know."""
    memory = _memory(config, data_dir, None, None, auto_index=False)
    from aura.common.text import printable

    for label, learned in sorted(memory.labels.items().items()):
        # the description is the operator's words off the bus: shown, never obeyed by the terminal
        typer.echo(f"{printable(label, newlines=False)}\t{printable(learned.description, newlines=False, limit=500)}"
                   f"\t(session {printable(learned.session, newlines=False)})")


@knowledge_app.command("index")
def index(  # noqa: PLR0917 (a typer command: one parameter per option)
    path: Annotated[Path, typer.Argument(help="A folder (or file) of Markdown and text documents.")],
    rebuild: Annotated[bool, typer.Option(help="Empty the knowledge collection first.")] = False,
    data_dir: DataDirOption = None, url: UrlOption = None, embedding: EmbeddingOption = None,
    config: ConfigOption = None,
) -> None:
    """Chunk the documents into the knowledge collection; a document indexed before is replaced."""
    from aura.services.memory.knowledge import index_path
    from aura.services.memory.store import StoreError

    memory = _memory(config, data_dir, url, embedding, auto_index=False)
    store = _open(memory)
    try:
        if rebuild:
            store.delete("knowledge", [str(r.id) for r in store.scroll("knowledge")])
        files, chunks = index_path(store, path, memory.settings.chunk_chars)
    except (StoreError, OSError) as exc:
        typer.echo(f"aura knowledge: {exc}", err=True)
        raise typer.Exit(1) from None
    finally:
        memory.close()
    typer.echo(f"indexed {files} files as {chunks} chunks")


@knowledge_app.command("search")
def search(  # noqa: PLR0917 (a typer command: one parameter per option)
    text: Annotated[str, typer.Argument(help="What to look for.")],
    k: Annotated[int, typer.Option(help="How many chunks.")] = 3,
    data_dir: DataDirOption = None, url: UrlOption = None, embedding: EmbeddingOption = None,
    config: ConfigOption = None,
) -> None:
    """Search the knowledge collection directly (with `aura memory` stopped, in local mode)."""
    from aura.common.schemas import SearchQuery

    memory = _memory(config, data_dir, url, embedding)
    _open(memory)
    result = memory.search("knowledge", SearchQuery(text=text, k=k))
    memory.close()
    if result.error:
        typer.echo(f"aura knowledge: {result.error}", err=True)
        raise typer.Exit(1)
    for hit in result.hits:
        p = hit.payload
        typer.echo(f"{hit.score:.4f}  {p.get('source')} — {p.get('section')}\n    {p.get('text', '')[:200]}\n"
                   f"    sources: {'; '.join(p.get('sources', []))}")
