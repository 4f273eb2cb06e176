"""The service lifecycle: a loop over the inbox that survives bad input and stops on SIGINT/SIGTERM."""

import contextlib
import logging
import os
import signal
import subprocess
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from types import FrameType

from aura.common import heap
from aura.common.bus import Inbox, Message
from aura.common.logs import Throttled
from aura.common.schemas import PayloadError

TALLY_EVERY = 60.0  # s of wall time between the lines that count what a service dropped
TRIM_EVERY = 10.0  # s of wall time between hand-backs of freed heap memory (aura.common.heap): a few ms each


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

    A payload that cannot be read is skipped with one WARNING line per key at most every 30 s; any other
    error in ``handle`` is logged with its traceback the first time (per key and kind of error), then counted
    in the same way, so that a stream of bad messages neither takes a service down nor floods its log. What
    was dropped is counted (every service's throttled problems, `Throttled.tally`) and said once a minute
    while it grows, and on the way out.
    """
    warn = Throttled(log)
    seen_failures: set[tuple[str, str]] = set()
    start = Throttled.tally()  # what other loops of this process counted before is theirs
    reported: Counter[str] = Counter()
    next_tally = time.monotonic() + TALLY_EVERY
    next_trim = time.monotonic() + TRIM_EVERY
    next_tick = time.monotonic() + tick_interval
    try:
        while not stop.is_set():
            timeout = max(0.0, next_tick - time.monotonic()) if tick else 0.2
            message = inbox.get(timeout=min(timeout, 0.2))
            if message is not None:
                try:
                    handle(message)
                except PayloadError as exc:
                    warn.warning(f"payload:{message.tag}", "ignored a payload on %s: %s", message.key, str(exc)[:300])
                except Exception as exc:
                    failure = (message.tag, type(exc).__name__)
                    if failure not in seen_failures:
                        seen_failures.add(failure)
                        warn.totals[f"failed:{message.tag}"] += 1
                        log.exception("failed to handle a message on %s; carrying on", message.key)
                    else:
                        warn.warning(f"failed:{message.tag}", "failed again on a message on %s (%r); carrying on",
                                     message.key, exc)
                # Let go of the message now: a query is answered (its final reply sent) only when dropped.
                message = None
            now = time.monotonic()
            if tick and now >= next_tick:
                next_tick = now + tick_interval
                try:
                    tick(now)
                except Exception as exc:
                    if ("tick", type(exc).__name__) not in seen_failures:
                        seen_failures.add(("tick", type(exc).__name__))
                        log.exception("periodic work failed; carrying on")
                    else:
                        warn.warning("tick", "periodic work failed again (%r); carrying on", exc)
            if now >= next_tally:
                next_tally = now + TALLY_EVERY
                reported = _say_tally(log, start, reported, inbox)
            if now >= next_trim:
                next_trim = now + TRIM_EVERY
                heap.give_back()
    finally:
        _say_tally(log, start, reported, inbox, final=True)


def _say_tally(log: logging.Logger, start: "Counter[str]", reported: "Counter[str]", inbox: Inbox,
               final: bool = False) -> "Counter[str]":
    """One line with what was dropped or failed since ``start``, if anything new was; the tally said."""
    tally = Throttled.tally()
    tally.subtract(start)
    tally["inbox_full"] = inbox.dropped  # samples let go because the loop fell behind: the oldest first
    tally = +tally
    if tally != reported or (final and tally):
        log.warning("%s: %s", "dropped or failed in all" if final else "dropped or failed so far",
                    ", ".join(f"{kind} {n}" for kind, n in tally.most_common()))
    return tally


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
