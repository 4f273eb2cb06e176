"""`aura agent-a`: the state anomaly characterisation agent (the bare command serves)."""

import json
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from aura.common.cli import ConfigOption, Session, session_options

if TYPE_CHECKING:
    from aura.common.llm import StructuredChat
    from aura.services.agent_a.config import AgentASettings

app = typer.Typer(help="Agent A: anomalies become problem characterisations, helped by past confirmed cases.")

LLMOption = Annotated[str | None, typer.Option("--llm", help="Backend: rules (deterministic) or ollama.")]
ModelOption = Annotated[str | None, typer.Option("--model", help="The Ollama model (default gemma3:4b).")]
HostOption = Annotated[
    str | None, typer.Option("--ollama-host", help="The Ollama server; default: configuration, else OLLAMA_HOST.")
]
TimeoutOption = Annotated[
    float | None, typer.Option("--timeout", help="Seconds the LLM gets per answer, retries included.")
]


def _settings(config: Path | None, llm: str | None, model: str | None, host: str | None,
              timeout: float | None) -> "AgentASettings":
    import msgspec

    from aura.common.config import ConfigError, load_section
    from aura.common.llm import LLMSettings
    from aura.services.agent_a.config import AgentASettings

    settings = load_section("agent_a", AgentASettings, file=config)
    flags = {k: v for k, v in {"backend": llm, "model": model, "host": host, "timeout_s": timeout}.items()
             if v is not None}
    try:
        merged = msgspec.convert({**msgspec.to_builtins(settings.llm), **flags}, LLMSettings)
    except msgspec.ValidationError as exc:
        raise ConfigError(f"[agent_a.llm] with the command's flags: {exc}") from None
    return msgspec.structs.replace(settings, llm=merged)


def _chat(settings: "AgentASettings") -> "StructuredChat | None":
    from aura.common.llm import StructuredChat, resolve_host

    if settings.llm.backend != "ollama":
        return None
    return StructuredChat(settings.llm, host=resolve_host(settings.llm, os.environ))


@app.callback(invoke_without_command=True)
@session_options
def main(
    ctx: typer.Context,
    llm: LLMOption = None,
    model: ModelOption = None,
    ollama_host: HostOption = None,
    timeout: TimeoutOption = None,
    *,
    session: Session,
) -> None:
    """Serve: characterise every anomaly on <root>/anomaly and publish it on <root>/characterisation."""
    if ctx.invoked_subcommand is not None:
        return
    from aura.common.cli import exit_on
    from aura.common.config import ConfigError
    from aura.common.logs import setup_logging
    from aura.common.service import shutdown_on_signals
    from aura.services.agent_a.service import serve

    setup_logging(session.log_level)
    with exit_on("aura agent-a", ConfigError):
        settings = _settings(session.config, llm, model, ollama_host, timeout)
    bus = session.bus("aura agent-a")
    chat = _chat(settings)
    with shutdown_on_signals() as stop:
        serve(settings, bus, chat, stop)


@app.command("characterise")
def characterise_file(  # noqa: PLR0917 (a typer command: one parameter per option)
    anomaly: Annotated[Path, typer.Argument(help="An aura.anomaly/1 payload: a JSON file, or msgpack bytes.")],
    cases: Annotated[Path | None, typer.Option("--cases", help="A JSON list of retrieved cases.")] = None,
    config: ConfigOption = None,
    llm: LLMOption = None,
    model: ModelOption = None,
    ollama_host: HostOption = None,
    timeout: TimeoutOption = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print the whole aura.characterisation/1 as JSON.")] = False,
) -> None:
    """Characterise one anomaly from a file, without the bus (memory's cases from --cases)."""
    import msgspec

    from aura.common.config import ConfigError
    from aura.common.schemas import Anomaly, PayloadError, RetrievedCase, decode, from_builtins, to_builtins
    from aura.services.agent_a.characterise import characterise

    try:
        settings = _settings(config, llm, model, ollama_host, timeout)
        raw = anomaly.read_bytes()
        payload = (from_builtins(json.loads(raw), Anomaly) if raw.lstrip()[:1] == b"{"
                   else decode(raw, Anomaly))
        retrieved = msgspec.json.decode(cases.read_bytes(), type=list[RetrievedCase]) if cases else []
    except (OSError, ValueError, ConfigError, PayloadError, msgspec.ValidationError) as exc:
        typer.echo(f"agent-a: {exc}", err=True)
        raise typer.Exit(2) from None
    result = characterise(payload, retrieved, _chat(settings), settings=settings)
    if as_json:
        sys.stdout.write(json.dumps(to_builtins(result), ensure_ascii=False) + "\n")
        return
    typer.echo(result.text)
    if result.suspected:
        typer.echo(f"suspected: {result.suspected.label} ({result.suspected.confidence:.0%})"
                   + (f", check: {result.check}" if result.check else ""))
    typer.echo(f"backend: {result.backend}, {result.elapsed_ms:.1f} ms")
