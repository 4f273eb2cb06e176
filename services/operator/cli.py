"""`aura operator`: the pilot's dialog client (the bare command is interactive; subcommands do one thing)."""

from collections.abc import Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING, Annotated

import typer

from aura.common.cli import Session, session_options

if TYPE_CHECKING:
    from aura.services.operator.client import OperatorClient

PIPE_WIDTH = 200

app = typer.Typer(help="The operator's dialog client: sessions, hypotheses, checks, and your replies.")


@contextmanager
def _client(ctx: typer.Context, session: Session) -> Iterator["OperatorClient"]:
    """The client on the session's flags, given after the subcommand or before it (``aura operator --connect X``)."""
    from rich.console import Console

    from aura.common.bus import ALONE_AFTER_S, connected, open_bus
    from aura.common.logs import setup_logging
    from aura.common.taxonomy import load_taxonomy
    from aura.services.operator.client import OperatorClient

    outer = ctx.obj if isinstance(ctx.obj, Session) else None
    session = session.merged(outer)
    setup_logging(session.log_level)
    bus_config = session.bus("aura operator")
    with open_bus(bus_config, "operator") as bus:
        if bus_config.connect and not connected(bus.session, ALONE_AFTER_S):
            typer.echo(f"aura operator: nothing answers at {', '.join(bus_config.connect)}", err=True)
            raise typer.Exit(1)
        console = Console()
        if not console.is_terminal:  # through a pipe: wide enough that a table's cells keep their words whole
            console = Console(width=PIPE_WIDTH)
        yield OperatorClient(bus, load_taxonomy(), console)


@app.callback(invoke_without_command=True)
@session_options
def main(ctx: typer.Context, *, session: Session) -> None:
    """Talk with Agent B: see its hypotheses and the check it asks for, and reply."""
    ctx.obj = session
    if ctx.invoked_subcommand is not None:
        return
    from aura.common.service import shutdown_on_signals

    with _client(ctx, Session()) as client, shutdown_on_signals() as stop:
        client.interactive(stop)


WaitOption = Annotated[float, typer.Option("--wait", help="Seconds to wait for agent_b's answer.")]


@app.command("sessions")
@session_options
def sessions(ctx: typer.Context, *, session: Session) -> None:
    """List the dialog sessions agent_b holds."""
    from aura.services.operator.view import sessions_table

    with _client(ctx, session) as client:
        client.fetch_history()
        client.console.print(sessions_table(client.sessions, None))


@app.command("show")
@session_options
def show(ctx: typer.Context, which: Annotated[str | None, typer.Argument(
        metavar="SESSION", help="Session id; all if omitted.")] = None, *, session: Session) -> None:
    """Print a session's whole dialog, even one that opened before this client started."""
    with _client(ctx, session) as client:
        client.fetch_history(which)
        for sid in [which] if which else client.sessions.ids():
            client.show(sid)
        if which and not client.sessions.ordered(which):
            typer.echo(f"no session {which!r} (is agent_b up?)", err=True)
            raise typer.Exit(1)


@app.command("send")
@session_options
def send(ctx: typer.Context, which: Annotated[str, typer.Argument(metavar="SESSION", help="Session id.")],
         line: Annotated[str, typer.Argument(help='A reply or command, e.g. "confirm tether_snag".')],
         wait: Annotated[float | None, typer.Option(
             "--wait", help="Give up after this many seconds (default: resend until answered, or Ctrl-C).")] = None,
         *, session: Session) -> None:
    """Send one reply or command to a session and print agent_b's answer, resending until it comes."""
    from aura.common.commands import Nominal, Problem, Say, parse
    from aura.common.service import shutdown_on_signals
    from aura.services.operator.view import render_turn

    with _client(ctx, session) as client:
        client.fetch_history(which)
        last = client.sessions.last_agent(which)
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
                answer = client.send_and_wait(which, command, wait, stop=stop)
        except ValueError as exc:  # what agent_b would refuse (PayloadError is one)
            typer.echo(f"not sent: {exc}", err=True)
            raise typer.Exit(2) from None
        if answer is None:
            typer.echo("agent_b did not answer: stopped" + (f" after {wait:g} s" if wait is not None else ""),
                       err=True)
            raise typer.Exit(1)
        client.console.print(render_turn(answer, client.taxonomy))


@app.command("nominal")
@session_options
def nominal(ctx: typer.Context, state: Annotated[str, typer.Argument(help="on or off")],
            wait: WaitOption = 3.0, *, session: Session) -> None:
    """Tell the detector that running is operator-verified normal (on) or not (off)."""
    if state not in ("on", "off"):
        typer.echo("nominal takes on or off", err=True)
        raise typer.Exit(2)
    with _client(ctx, session) as client:
        if not client.nominal(state == "on", wait=wait):
            typer.echo("no detector is listening on the bus; sent anyway", err=True)
            raise typer.Exit(1)
