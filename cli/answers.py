"""The pilot's replies in `aura demo --interactive`, read off the terminal (or a pipe) without holding the bus.

A thread reads stdin line by line into a queue; the demo's loop, which alone reads the bus, takes a line when a
question waits for one. So the vehicle, the agents and the screen go on while the pilot thinks, a piped script
answers question after question, and a script that runs out hands the rest to the scripted pilot, saying so.
"""

import queue
import sys
import threading
from typing import IO

_EOF = None


class Lines:
    """stdin's lines as they come; ``None`` once it is over."""

    def __init__(self, stream: IO[str] | None = None) -> None:
        self.stream = stream or sys.stdin
        self.tty = self.stream.isatty()
        self._queue: queue.Queue[str | None] = queue.Queue()
        self.ended = False
        threading.Thread(target=self._read, name="pilot-input", daemon=True).start()

    def _read(self) -> None:
        try:
            for line in self.stream:
                self._queue.put(line.rstrip("\n"))
        except (OSError, ValueError):  # a closed terminal
            pass
        self._queue.put(_EOF)

    def take(self) -> str | None:
        """The next line if one came, else None (and ``ended`` once stdin is over)."""
        if self.ended:
            return None
        try:
            line = self._queue.get_nowait()
        except queue.Empty:
            return None
        if line is _EOF:
            self.ended = True
        return line
