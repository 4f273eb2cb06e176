"""`aura agent-b`: the diagnostic reasoning agent and its dialog sessions (the bare command serves)."""

import os
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from aura.common.cli import ConfigOption, Session, session_options

if TYPE_CHECKING:
    from aura.services.agent_b.backend import Reasoner
    from aura.services.agent_b.config import AgentBSettings

app = typer.Typer(help="The diagnostic reasoning agent (Agent B) and its dialog sessions with the operator.")

LLMOption = Annotated[str | None, typer.Option("--llm", show_default="rules",
                                               help="rules (deterministic) or ollama.")]
ModelOption = Annotated[str | None, typer.Option("--model", show_default="gemma3:27b",
                                                   help="Ollama model for Agent B.")]
HostOption = Annotated[str | None, typer.Option("--ollama-host", help="Ollama's URL (else OLLAMA_HOST, else local).")]
StateOption = Annotated[Path | None, typer.Option("--state-dir", show_default="state/agent_b",
                                                  help="Where each session's file is kept.")]


def build_reasoner(settings: "AgentBSettings") -> "Reasoner":
    """The reasoner the settings ask for; the LLM one needs the ollama client, imported here."""
    from aura.common.llm import LLMSettings, StructuredChat, resolve_host
    from aura.services.agent_b.backend import RulesReasoner
    from aura.services.agent_b.llm_backend import LLMReasoner

    if settings.llm == "rules":
        return RulesReasoner()
    llm = LLMSettings(backend="ollama", host=settings.ollama_host, model=settings.model,
                      timeout_s=settings.llm_timeout)
    return LLMReasoner(StructuredChat(llm, host=resolve_host(llm, os.environ)), cooldown=settings.llm_cooldown)


@app.callback(invoke_without_command=True)
@session_options
def main(
    ctx: typer.Context,
    llm: LLMOption = None,
    model: ModelOption = None,
    ollama_host: HostOption = None,
    state_dir: StateOption = None,
    *,
    session: Session,
) -> None:
    """Serve: open a dialog on each characterisation, talk with the operator, send confirmed diagnoses."""
    if ctx.invoked_subcommand is not None:
        return
    from aura.common.service import shutdown_on_signals
    from aura.services.agent_b.config import AgentBSettings
    from aura.services.agent_b.service import serve

    settings, bus = session.setup("aura agent-b", "agent_b", AgentBSettings, {
        "llm": llm, "model": model, "ollama_host": ollama_host, "state_dir": str(state_dir) if state_dir else None})
    state = Path(settings.state_dir)
    try:
        state.mkdir(parents=True, exist_ok=True)
        if not os.access(state, os.W_OK):
            raise PermissionError("not writable")
    except OSError as exc:
        typer.echo(f"aura agent-b: the state directory {state} cannot hold the sessions: {exc}", err=True)
        raise typer.Exit(2) from None
    reasoner = build_reasoner(settings)
    try:
        with shutdown_on_signals() as stop:
            serve(settings, bus, reasoner, stop)
    finally:
        close = getattr(getattr(reasoner, "chat", None), "close", None)
        if callable(close):
            close()  # the ollama client's connection pool


@app.command("sessions")
def sessions(state_dir: StateOption = None, config: ConfigOption = None) -> None:
    """List the sessions kept in the state directory (no bus needed)."""
    from rich.console import Console
    from rich.table import Table

    from aura.common.config import ConfigError, load_section
    from aura.services.agent_b.config import AgentBSettings
    from aura.services.agent_b.store import FileStore

    try:
        settings = load_section("agent_b", AgentBSettings, file=config,
                                overrides={"state_dir": str(state_dir) if state_dir else None})
    except ConfigError as exc:
        typer.echo(f"aura agent-b: {exc}", err=True)
        raise typer.Exit(2) from None
    table = Table("session", "vehicle", "status", "turns", "anomalies", "diagnosis")
    for s in FileStore(settings.state_dir).load_all():
        diag = "-" if s.diagnosis is None else ("acknowledged" if s.acked else "awaiting memory")
        table.add_row(s.session, s.vehicle, s.status, str(len(s.transcript)), ", ".join(s.anomaly_ids), diag)
    Console().print(table)
