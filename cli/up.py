"""`aura up`: several services under one supervisor, and `aura router`, the hub they meet at.

The supervisor runs each service as its own child process, in its own process group, so that a
terminal's Ctrl-C reaches the supervisor alone and the supervisor decides how the children stop: SIGINT
to each, then SIGTERM and SIGKILL for those still running after a deadline. A child that exits while
the supervisor is not stopping is started again after a growing delay, and the log says so.

The pure part (:class:`RestartPolicy`, :class:`Plan`) decides when each service starts; the process
part (:class:`Supervisor`) only spawns, polls and signals, so the policy is tested without processes.
"""

import contextlib
import enum
import logging
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Protocol

import typer

from aura.common.backoff import Backoff
from aura.common.cli import Session, session_options

log = logging.getLogger("aura.up")

# What `aura <words>` runs each service; data, so that tests (and new services) can swap them.
SERVICE_COMMANDS: dict[str, tuple[str, ...]] = {
    "telemetry": ("telemetry",),
    "twin": ("twin",),
    "detector": ("detector",),
    "memory": ("memory",),
    "agent-a": ("agent-a",),
    "agent-b": ("agent-b",),
    "gcs-bridge": ("gcs-bridge",),
}
# In no group: `aura up` leaves the pilot's MAVLink network alone (a unit of its own, or `aura demo`, runs it).
OFF_BY_DEFAULT = ("gcs-bridge",)
# The identity (certificate, and so deploy/zenoh/<identity>.json5) each service has on a secured link.
IDENTITIES: dict[str, str] = {
    "telemetry": "vehicle",
    "twin": "vehicle",
    "detector": "vehicle",
    "memory": "memory",  # only memory may acknowledge diagnoses and answer searches
    "agent-a": "topside",
    "agent-b": "agent_b",  # only agent_b may publish diagnoses, so it has a certificate of its own
    "gcs-bridge": "topside",
}
ROUTER = "router"
# The hub that `aura up` starts when it is not told where another one is.
DEFAULT_HUB = "tcp/127.0.0.1:7447"


class Only(enum.StrEnum):
    edge = "edge"
    host = "host"


GROUPS: dict[Only, tuple[str, ...]] = {
    Only.edge: ("telemetry", "twin", "detector"),
    Only.host: ("memory", "agent-a", "agent-b"),
}


# --- the pure part: when does each service (re)start -------------------------------------------------


@dataclass(frozen=True)
class RestartPolicy:
    """Exponential backoff over consecutive short runs; a run that lasted counts as healthy again."""

    initial: float = 0.5
    factor: float = 2.0
    maximum: float = 30.0
    stable_after: float = 30.0  # a run at least this long resets the backoff

    def delay(self, failures: int) -> float:
        """The wait before the restart that follows ``failures`` consecutive short runs (>= 1)."""
        return Backoff(self.initial, self.factor, self.maximum).wait(failures)


@dataclass
class ServiceState:
    name: str
    failures: int = 0  # consecutive runs shorter than the policy's stable_after
    restarts: int = 0
    started_at: float | None = None  # set while running
    due_at: float | None = 0.0  # when to start next; None while running


@dataclass(frozen=True)
class Exit:
    """What the plan decided about a child that exited."""

    name: str
    code: int
    restart_in: float
    restarts: int


class Plan:
    """The supervision state of every service: which are due to start, and when after an exit."""

    def __init__(self, names: Sequence[str], policy: RestartPolicy) -> None:
        if len(set(names)) != len(names):
            raise ValueError(f"service names repeat: {list(names)}")
        self.policy = policy
        self.states = {name: ServiceState(name) for name in names}

    def due(self, now: float) -> list[str]:
        """Services not running whose start time has come, in their configured order."""
        return [s.name for s in self.states.values() if s.due_at is not None and s.due_at <= now]

    def started(self, name: str, now: float) -> None:
        state = self.states[name]
        state.started_at = now
        state.due_at = None

    def exited(self, name: str, code: int, now: float) -> Exit:
        state = self.states[name]
        ran = now - state.started_at if state.started_at is not None else 0.0
        state.failures = 1 if ran >= self.policy.stable_after else state.failures + 1
        delay = self.policy.delay(state.failures)
        state.started_at = None
        state.due_at = now + delay
        state.restarts += 1
        return Exit(name, code, delay, state.restarts)

    def next_due(self) -> float | None:
        pending = [s.due_at for s in self.states.values() if s.due_at is not None]
        return min(pending) if pending else None


def describe_exit(code: int) -> str:
    """``code 1`` or ``signal SIGKILL``: Popen reports death by signal N as -N."""
    if code < 0:
        try:
            return f"signal {signal.Signals(-code).name}"
        except ValueError:
            return f"signal {-code}"
    return f"code {code}"


# --- the process part ---------------------------------------------------------------------------------


class Child(Protocol):
    pid: int

    def poll(self) -> int | None: ...

    def wait(self, timeout: float | None = None) -> int: ...


_PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:
    # Runs in the child before exec: Linux sends it SIGTERM if the supervisor dies, even by SIGKILL,
    # so that no service is left running unsupervised.
    import ctypes

    ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)


def spawn_in_own_group(argv: Sequence[str]) -> Child:
    # process_group=0: a group of its own, so the terminal's Ctrl-C goes to the supervisor only.
    return subprocess.Popen(list(argv), process_group=0,
                            preexec_fn=_die_with_parent if sys.platform == "linux" else None)  # noqa: PLW1509


def _signal_group(child: Child, signum: signal.Signals) -> None:
    with contextlib.suppress(ProcessLookupError):
        os.killpg(child.pid, signum)


@dataclass
class Supervisor:
    """Runs the commands of a :class:`Plan`, restarts what exits, and stops everything on request."""

    commands: Mapping[str, Sequence[str]]
    policy: RestartPolicy = field(default_factory=RestartPolicy)
    stop_timeout: float = 10.0  # SIGINT, then this long before SIGTERM
    kill_timeout: float = 3.0  # SIGTERM, then this long before SIGKILL
    poll_interval: float = 0.1
    spawn: Callable[[Sequence[str]], Child] = spawn_in_own_group
    clock: Callable[[], float] = time.monotonic
    # Stopped after all the others, e.g. the hub, so that the services can still talk while they stop.
    last: tuple[str, ...] = ()
    children: dict[str, Child] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.plan = Plan(list(self.commands), self.policy)

    def _start(self, name: str) -> None:
        try:
            child = self.spawn(self.commands[name])
        except OSError as exc:
            # A missing executable behaves like a crash: retried with backoff, and said once each time.
            self.plan.started(name, self.clock())
            decision = self.plan.exited(name, 127, self.clock())
            log.error("%s could not start (%s); retrying in %.1f s", name, exc, decision.restart_in)
            return
        self.plan.started(name, self.clock())
        self.children[name] = child
        log.info("%s started (pid %d)", name, child.pid)

    def step(self) -> None:
        """Reap what exited, start what is due."""
        for name, child in list(self.children.items()):
            code = child.poll()
            if code is None:
                continue
            del self.children[name]
            decision = self.plan.exited(name, code, self.clock())
            log.warning(
                "%s exited with %s; restarting in %.1f s (restart %d)",
                name, describe_exit(code), decision.restart_in, decision.restarts,
            )
        for name in self.plan.due(self.clock()):
            self._start(name)

    def run(self, stop: threading.Event) -> None:
        try:
            while not stop.is_set():
                self.step()
                stop.wait(self.poll_interval)
        finally:
            self.stop_all()

    def stop_all(self) -> None:
        """Stop every child: the others first, then those named in ``last``."""
        first = {n: c for n, c in self.children.items() if n not in self.last}
        then = {n: c for n, c in self.children.items() if n in self.last}
        self.children.clear()
        for wave in (first, then):
            self._stop(wave)

    def _stop(self, running: dict[str, Child]) -> None:
        """SIGINT to each child, then SIGTERM and SIGKILL to those still there after each deadline."""
        for signum, timeout in ((signal.SIGINT, self.stop_timeout), (signal.SIGTERM, self.kill_timeout),
                                (signal.SIGKILL, self.kill_timeout)):
            if not running:
                break
            if signum != signal.SIGINT:
                log.warning("%s still running; sending %s", ", ".join(running), signum.name)
            for child in running.values():
                _signal_group(child, signum)
            deadline = self.clock() + timeout
            for name, child in list(running.items()):
                try:
                    code = child.wait(timeout=max(0.0, deadline - self.clock()))
                except subprocess.TimeoutExpired:
                    continue
                log.info("%s stopped (%s)", name, describe_exit(code))
                del running[name]


# --- the commands -------------------------------------------------------------------------------------


PathLike = Path | str | None


def bus_flags(config: PathLike, zenoh: PathLike, connect: Sequence[str]) -> list[str]:
    flags: list[str] = []
    if config:
        flags += ["--config", str(config)]
    if zenoh:
        flags += ["--zenoh", str(zenoh)]
    for endpoint in connect:
        flags += ["--connect", endpoint]
    return flags


def dialable(endpoint: str) -> str:
    """An endpoint a local child can connect to: a wildcard listen address becomes loopback."""
    proto, _, address = endpoint.partition("/")
    host, sep, port = address.rpartition(":")
    if host in ("0.0.0.0", "[::]"):
        host = "127.0.0.1" if host == "0.0.0.0" else "[::1]"
    return f"{proto}/{host}{sep}{port}" if sep else endpoint


def zenoh_file(zenoh: PathLike, name: str) -> PathLike:
    """``--zenoh`` for one service: the file itself, or ``<identity>.json5`` when it names a folder."""
    if zenoh is None or not Path(str(zenoh)).is_dir():
        return zenoh
    return Path(str(zenoh)) / f"{IDENTITIES.get(name, name)}.json5"


def build_commands(
    names: Sequence[str],
    *,
    config: PathLike = None,
    zenoh: PathLike = None,
    connect: Sequence[str] = (),
    listen: Sequence[str] = (),
    log_level: str = "INFO",
    python: str = sys.executable,
    program: Sequence[str] | None = None,
    service_commands: Mapping[str, Sequence[str]] = SERVICE_COMMANDS,
) -> dict[str, list[str]]:
    """The argv of every child.

    The services meet at a hub, a Zenoh router started as the first child, unless the user says where
    to meet instead (``--zenoh`` or ``--connect`` without ``--listen``): then every flag goes through.
    The hub listens on ``--listen`` (default :data:`DEFAULT_HUB`) and the services connect to it.
    A ``zenoh`` folder (such as /etc/aura) gives each service its own ``<identity>.json5`` in it.
    """
    unknown = [n for n in names if n not in service_commands]
    if unknown:
        raise ValueError(f"unknown service(s) {', '.join(unknown)}; known: {', '.join(service_commands)}")
    base = list(program) if program is not None else [python, "-m", "aura"]
    level = ["--log-level", log_level]
    commands: dict[str, list[str]] = {}
    connect_to = list(connect)
    if listen or not (zenoh or connect):
        hub = list(listen) or [DEFAULT_HUB]
        hub_flags = [f for e in hub for f in ("--listen", e)]
        # The hub runs from this module, so it needs no wiring in the `aura` program.
        commands[ROUTER] = [python, "-m", "aura.up", ROUTER, *bus_flags(config, None, connect), *hub_flags, *level]
        connect_to = [*(dialable(e) for e in hub), *connect]
    for name in names:
        session = zenoh_file(zenoh, name)
        commands[name] = [*base, *service_commands[name], *bus_flags(config, session, connect_to), *level]
    return commands


OnlyOption = Annotated[
    Only | None,
    typer.Option("--only", help="Only the vehicle's services (edge) or the topside host's (host)."),
]


@session_options
def up(
    *,
    only: OnlyOption = None,
    stop_timeout: Annotated[
        float, typer.Option("--stop-timeout", help="Seconds between SIGINT and SIGTERM when stopping.")
    ] = 10.0,
    standby: Annotated[
        bool, typer.Option("--standby", help="Keep a warm spare of each service, promoted when it exits: a restart "
                                              "within a second, for the memory of a second process each.")
    ] = False,
    session: Session,
) -> None:
    """Run several services under one supervisor; a crashed one is restarted, Ctrl-C stops all.

    edge: telemetry, twin, detector; host: memory, agent-a, agent-b; all six by default.
    Without --zenoh or --connect the services meet at a Zenoh router that `aura up` starts on --listen
    (default tcp/127.0.0.1:7447); otherwise the flags go to every service. A --zenoh folder (/etc/aura)
    gives each service its identity's file there: vehicle.json5, topside.json5, memory.json5 or agent_b.json5.
    """
    from aura.common.logs import setup_logging

    setup_logging(session.log_level)
    names = GROUPS[only] if only else (*GROUPS[Only.edge], *GROUPS[Only.host])
    commands = build_commands(names, config=session.config, zenoh=session.zenoh, connect=session.connect,
                              listen=session.listen, log_level=session.log_level)
    supervise(commands, stop_timeout=stop_timeout, standby=standby)


def supervise(commands: Mapping[str, Sequence[str]], *, stop_timeout: float = 10.0, kill_timeout: float = 3.0,
              standby: bool = False) -> None:
    """Supervise ``commands`` (name → argv) until SIGINT, SIGTERM or SIGHUP, then stop them all; ``standby``:
    with a warm spare of each (aura.standby)."""
    from aura.common.service import shutdown_on_signals
    from aura.standby import Spares, popen

    spares = Spares(lambda argv, spare: popen(argv, spare, process_group=0, preexec_fn=_die_with_parent
                                              if sys.platform == "linux" else None)) if standby else None

    log.info("supervising %s", ", ".join(commands))
    with shutdown_on_signals() as stop:
        # A closed terminal hangs up the supervisor; the children, in groups of their own, would not hear it.
        previous = signal.signal(signal.SIGHUP, lambda _signum, _frame: stop.set())
        try:
            Supervisor(commands, stop_timeout=stop_timeout, kill_timeout=kill_timeout, last=(ROUTER,),
                       spawn=spares or spawn_in_own_group).run(stop)
        finally:
            signal.signal(signal.SIGHUP, previous)
            if spares is not None:
                spares.close()
    log.info("all stopped")


@session_options
def router(*, session: Session) -> None:
    """A Zenoh router for AURA's services, for hosts without zenohd.

    It reads the same JSON5 file as zenohd (--zenoh), TLS and access control included, and runs until
    Ctrl-C or SIGTERM.
    """
    import msgspec
    import zenoh as zenoh_api

    from aura.common.bus import zenoh_config
    from aura.common.logs import setup_logging
    from aura.common.service import shutdown_on_signals

    setup_logging(session.log_level)
    bus = msgspec.structs.replace(session.bus("aura router"), mode="router")
    conf = zenoh_config(bus)
    with shutdown_on_signals() as stop, zenoh_api.open(conf) as opened:
        # Printed once the listeners are bound: tests and scripts wait for this line.
        log.info("router %s ready, listening on %s", opened.zid(), conf.get_json("listen/endpoints"))
        stop.wait()


def main() -> None:
    """``python -m aura.up [up|router] ...`` before (or without) the `aura` program's wiring."""
    from aura.standby import gate

    gate()  # the hub's warm spare, under `aura up --standby`
    app = typer.Typer(no_args_is_help=True, pretty_exceptions_enable=False)
    app.command("up")(up)
    app.command(ROUTER)(router)
    app()


if __name__ == "__main__":
    main()
