"""Warm spares: a service restarted after a crash without waiting for Python to import it again.

A restarted service spends most of its start importing (qdrant-client alone takes 4-5 s of memory's start on a
loaded 2-core machine, and a process started at low priority waits longer still), not opening its session or its
state. A supervisor with spares keeps, beside each running service, a second process of the same command that
has imported what the service needs and waits on its stdin. When the service exits, the spare is promoted (one
line written to it) and starts at once from its imports; a new spare is started behind it.

A spare reads nothing of the service's state before it is promoted (settings, state files, the store and the
Zenoh session are opened after the line arrives), so it starts from what the dead process left. It declares no
liveliness token and holds no lock. It exits when its stdin closes (the supervisor stopped or died) and, on Linux,
when the supervisor dies. The cost is memory: each spare holds its service's imports (100-150 MB for memory).
"""

import contextlib
import importlib
import os
import subprocess
import sys
from collections.abc import Callable, Mapping, Sequence
from typing import IO, Any

ENV = "AURA_STANDBY"  # set in a spare's environment: wait on stdin after the imports

# What each command imports before it serves, beyond its own command module: what a spare loads ahead.
WARM: Mapping[str, tuple[str, ...]] = {
    "telemetry": ("aura.services.telemetry.service",),
    "twin": ("aura.services.twin.service", "aura.services.twin.core", "aura.common.vehicle.model"),
    "detector": ("aura.services.detector.service", "aura.services.detector.detector", "scipy.special"),
    "memory": ("aura.services.memory.service", "aura.reasoning.label_models", "scipy.optimize"),
    "agent-a": ("aura.services.agent_a.service",),
    "agent-b": ("aura.services.agent_b.service",),
    "gcs-bridge": ("aura.services.gcs_bridge.service",),
    "router": ("zenoh",),  # `python -m aura.up router`: little to import, but a cold start at low priority is slow
}


def command_of(argv: Sequence[str]) -> str | None:
    """The `aura` command an argv runs (``python -m aura memory ...`` → ``memory``), if it is one WARM knows."""
    return next((word for word in argv if word in WARM), None)


def gate(argv: Sequence[str] | None = None, stdin: IO[str] | None = None) -> None:
    """In a spare (``AURA_STANDBY`` set): import the command's modules, then wait for the line that promotes it.

    Returns once promoted, with ``AURA_STANDBY`` gone from the environment; exits when stdin closes unpromoted.
    Does nothing in a process that is not a spare.
    """
    if not os.environ.get(ENV):
        return
    del os.environ[ENV]  # not inherited by what the service may start itself
    from aura.app import COMMANDS

    name = command_of(sys.argv[1:] if argv is None else argv)
    modules = (COMMANDS[name].module, *WARM[name]) if name else ()
    for module in modules:
        importlib.import_module(module)
    line = (stdin or sys.stdin).readline()
    if not line:  # the supervisor went away before it needed this spare
        sys.exit(0)


class Spares:
    """A supervisor's ``spawn`` that keeps one warm spare per command and promotes it on the next start.

    ``start(argv, standby)`` starts a process (a spare when ``standby``, with a pipe on its stdin and ``ENV`` set).
    """

    def __init__(self, start: Callable[[Sequence[str], bool], "subprocess.Popen[bytes]"]) -> None:
        self.start = start
        self.spares: dict[tuple[str, ...], subprocess.Popen[bytes]] = {}
        self.promoted = 0  # starts that were promotions
        self.cold = 0  # starts that had no spare ready

    def __call__(self, argv: Sequence[str]) -> "subprocess.Popen[bytes]":
        key = tuple(argv)
        spare = self.spares.pop(key, None)
        child = self._promote(spare) if spare is not None else None
        if child is None:
            self.cold += 1
            child = self.start(argv, False)
        else:
            self.promoted += 1
        if command_of(argv) is not None:
            self.spares[key] = self.start(argv, True)
        return child

    def _promote(self, spare: "subprocess.Popen[bytes]") -> "subprocess.Popen[bytes] | None":
        if spare.poll() is not None or spare.stdin is None:
            return None
        try:
            spare.stdin.write(b"go\n")
            spare.stdin.close()
        except OSError:  # it died between the poll and the write
            spare.wait()
            return None
        return spare

    def close(self) -> None:
        """Stop every spare: its stdin closes, and it is killed if it does not exit at once."""
        for spare in self.spares.values():
            with contextlib.suppress(OSError):
                if spare.stdin is not None:
                    spare.stdin.close()
        for spare in self.spares.values():
            try:
                spare.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                spare.kill()
                spare.wait()
        self.spares.clear()


def popen(argv: Sequence[str], standby: bool, **kwargs: Any) -> "subprocess.Popen[bytes]":
    """``subprocess.Popen`` for :class:`Spares`: a spare gets a pipe on its stdin and ``ENV`` set."""
    if not standby:
        return subprocess.Popen(list(argv), **kwargs)
    env = {**(kwargs.pop("env", None) or os.environ), ENV: "1"}
    return subprocess.Popen(list(argv), stdin=subprocess.PIPE, env=env, **kwargs)
