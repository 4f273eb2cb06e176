"""`aura operator`: the pilot's dialog client (the bare command is interactive; subcommands do one thing)."""

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from aura.common.cli import ConfigOption, ConnectOption, ListenOption, LogLevelOption, ZenohOption

if TYPE_CHECKING:
    from aura.services.operator.client import OperatorClient

app = typer.Typer(help="The operator's dialog client: sessions, hypotheses, checks, and your replies.")


@contextmanager
def _client(config: Path | None, zenoh: Path | None, connect: list[str] | None, listen: list[str] | None,
            log_level: str) -> Iterator["OperatorClient"]:
    from rich.console import Console

    from aura.common.bus import open_bus
    from aura.common.cli import bus_from_flags, exit_on
    from aura.common.config import ConfigError
    from aura.common.logs import setup_logging
    from aura.common.taxonomy import load_taxonomy
    from aura.services.operator.client import OperatorClient

    setup_logging(log_level)
    with exit_on("aura operator", ConfigError):
        bus_config = bus_from_flags(config, zenoh, connect, listen)
    with open_bus(bus_config, "operator") as bus:
        yield OperatorClient(bus, load_taxonomy(), Console())


@app.callback(invoke_without_command=True)
def main(  # noqa: PLR0917 (a typer command: one parameter per option)
    ctx: typer.Context,
    config: ConfigOption = None,
    zenoh: ZenohOption = None,
    connect: ConnectOption = None,
    listen: ListenOption = None,
    log_level: LogLevelOption = "WARNING",
) -> None:
    """Talk with Agent B: see its hypotheses and the check it asks for, and reply."""
    ctx.obj = (config, zenoh, connect, listen, log_level)
    if ctx.invoked_subcommand is not None:
        return
    from aura.common.service import shutdown_on_signals

    with _client(config, zenoh, connect, listen, log_level) as client, shutdown_on_signals() as stop:
        client.interactive(stop)


WaitOption = Annotated[float, typer.Option("--wait", help="Seconds to wait for agent_b's answer.")]


@app.command("sessions")
def sessions(ctx: typer.Context) -> None:
    """List the dialog sessions agent_b holds."""
    from aura.services.operator.view import sessions_table

    with _client(*ctx.obj) as client:
        client.fetch_history()
        client.console.print(sessions_table(client.sessions, None))


@app.command("show")
def show(ctx: typer.Context, session: Annotated[str | None, typer.Argument(help="Session id; all if omitted.")] = None,
         ) -> None:
    """Print a session's whole dialog, even one that opened before this client started."""
    with _client(*ctx.obj) as client:
        client.fetch_history(session)
        for sid in [session] if session else client.sessions.ids():
            client.show(sid)
        if session and not client.sessions.ordered(session):
            typer.echo(f"no session {session!r} (is agent_b up?)", err=True)
            raise typer.Exit(1)


@app.command("send")
def send(ctx: typer.Context, session: Annotated[str, typer.Argument(help="Session id.")],
         line: Annotated[str, typer.Argument(help='A reply or command, e.g. "confirm tether_snag".')],
         wait: Annotated[float | None, typer.Option(
             "--wait", help="Give up after this many seconds (default: resend until answered, or Ctrl-C).")] = None,
         ) -> None:
    """Send one reply or command to a session and print agent_b's answer, resending until it comes."""
    from aura.common.commands import Nominal, Problem, Say, parse
    from aura.common.service import shutdown_on_signals
    from aura.services.operator.view import render_turn

    with _client(*ctx.obj) as client:
        client.fetch_history(session)
        last = client.sessions.last_agent(session)
        command = parse(line, client.taxonomy, last.check if last else None, client.learned_labels())
        if isinstance(command, Problem):
            typer.echo(command.message, err=True)
            raise typer.Exit(2)
        if isinstance(command, Nominal):
            if not client.nominal(command.on, wait=3.0 if wait is None else wait):
                typer.echo("no detector is listening on the bus", err=True)
            return
        if not isinstance(command, Say):
            typer.echo("send takes a reply or a command for the agent", err=True)
            raise typer.Exit(2)
        try:
            with shutdown_on_signals() as stop:
                answer = client.send_and_wait(session, command, wait, stop=stop)
        except ValueError as exc:  # what agent_b would refuse (PayloadError is one)
            typer.echo(f"not sent: {exc}", err=True)
            raise typer.Exit(2) from None
        if answer is None:
            typer.echo("agent_b did not answer: stopped" + (f" after {wait:g} s" if wait is not None else ""),
                       err=True)
            raise typer.Exit(1)
        client.console.print(render_turn(answer, client.taxonomy))


@app.command("nominal")
def nominal(ctx: typer.Context, state: Annotated[str, typer.Argument(help="on or off")],
            wait: WaitOption = 3.0) -> None:
    """Tell the detector that running is operator-verified normal (on) or not (off)."""
    if state not in ("on", "off"):
        typer.echo("nominal takes on or off", err=True)
        raise typer.Exit(2)
    with _client(*ctx.obj) as client:
        if not client.nominal(state == "on", wait=wait):
            typer.echo("no detector is listening on the bus; sent anyway", err=True)
            raise typer.Exit(1)
