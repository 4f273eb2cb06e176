"""The service lifecycle: a loop over the inbox that survives bad input and stops on SIGINT/SIGTERM."""

import contextlib
import logging
import os
import signal
import subprocess
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from types import FrameType

from aura.common.bus import Inbox, Message
from aura.common.schemas import PayloadError


@contextmanager
def _handling(signums: Sequence[int], handler: Callable[[int, FrameType | None], None]) -> Iterator[None]:
    """``handler`` for ``signums`` within the block (in the main thread only: Python allows no other); the
    previous handlers come back afterwards."""
    in_main = threading.current_thread() is threading.main_thread()
    previous = {s: signal.signal(s, handler) for s in signums} if in_main else {}
    try:
        yield
    finally:
        for signum, old in previous.items():
            signal.signal(signum, old)


@contextmanager
def shutdown_on_signals() -> Iterator[threading.Event]:
    """An event set by SIGINT or SIGTERM; the previous handlers come back afterwards."""
    stop = threading.Event()

    def handler(signum: int, _frame: FrameType | None) -> None:
        logging.getLogger("aura").info("received %s, stopping", signal.Signals(signum).name)
        stop.set()

    with _handling((signal.SIGINT, signal.SIGTERM), handler):
        yield stop


@contextmanager
def interrupt_on_signals(signums: Sequence[int] = (signal.SIGTERM, signal.SIGHUP)) -> Iterator[None]:
    """Within the block, ``signums`` interrupt the main thread as Ctrl-C does (KeyboardInterrupt).

    For a command that starts processes of its own (`aura demo`, `aura replay`): killed or hung up, it would
    otherwise die at once and leave them running, in process groups of their own; interrupted, its `with`
    blocks unwind and stop them. The previous handlers come back afterwards.
    """
    def handler(signum: int, _frame: FrameType | None) -> None:
        raise KeyboardInterrupt(signal.Signals(signum).name)

    with _handling(signums, handler):
        yield


def run_loop(
    inbox: Inbox,
    handle: Callable[[Message], None],
    stop: threading.Event,
    log: logging.Logger,
    *,
    tick: Callable[[float], None] | None = None,
    tick_interval: float = 0.5,
) -> None:
    """Hand every message to ``handle`` until ``stop`` is set; ``tick`` runs on wall-clock time.

    A payload that cannot be read is logged and skipped; any other error in ``handle`` is logged with
    its traceback and the loop goes on, so that one bad message never takes a service down.
    """
    next_tick = time.monotonic() + tick_interval
    while not stop.is_set():
        timeout = max(0.0, next_tick - time.monotonic()) if tick else 0.2
        message = inbox.get(timeout=min(timeout, 0.2))
        if message is not None:
            try:
                handle(message)
            except PayloadError as exc:
                log.warning("ignored a payload on %s: %s", message.key, exc)
            except Exception:
                log.exception("failed to handle a message on %s; carrying on", message.key)
            # Let go of the message now: a query is answered (its final reply sent) only when dropped.
            message = None
        if tick and time.monotonic() >= next_tick:
            next_tick = time.monotonic() + tick_interval
            try:
                tick(time.monotonic())
            except Exception:
                log.exception("periodic work failed; carrying on")


def stop_process_group(process: subprocess.Popen[bytes], signum: signal.Signals = signal.SIGTERM,
                       timeout: float = 10.0) -> int:
    """Stop a child started in a process group of its own: ``signum`` to the group, SIGKILL after
    ``timeout``. Returns its exit code."""
    if process.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(process.pid, signum)
    try:
        return process.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(process.pid, signal.SIGKILL)
        return process.wait(timeout=5.0)
