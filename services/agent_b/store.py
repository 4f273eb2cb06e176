"""Dialog sessions on disk: one msgpack file per session, replaced atomically after every turn.

A file is written beside its final name, flushed to disk, then renamed over the old one, so a crash
leaves either the previous turn's file or the new one, never half of either.
"""

import logging
import os
import tempfile
from pathlib import Path

import msgspec

from aura.common.logs import Throttled
from aura.services.agent_b.dialog import Session

log = logging.getLogger("aura.agent_b.store")

SUFFIX = ".session.msgpack"


class FileStore:
    def __init__(self, directory: str | Path) -> None:
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self._warn = Throttled(log)

    def path(self, session: str) -> Path:
        return self.directory / f"{session}{SUFFIX}"

    def save(self, session: Session) -> None:
        data = msgspec.msgpack.encode(session)
        fd, tmp = tempfile.mkstemp(dir=self.directory, prefix=f".{session.session}.", suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as handle:
                handle.write(data)
                handle.flush()
                os.fsync(handle.fileno())
            os.replace(tmp, self.path(session.session))
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        dir_fd = os.open(self.directory, os.O_RDONLY)
        try:
            os.fsync(dir_fd)  # the rename itself survives a power cut
        finally:
            os.close(dir_fd)

    def load_all(self) -> list[Session]:
        sessions = []
        for path in sorted(self.directory.glob(f"*{SUFFIX}")):
            try:
                sessions.append(msgspec.msgpack.decode(path.read_bytes(), type=Session))
            except (OSError, msgspec.DecodeError, msgspec.ValidationError) as exc:
                # Kept on disk for a person to look at; the other sessions go on.
                self._warn.warning(f"bad:{path.name}", "cannot read session file %s (%s); skipped", path, exc)
        return sessions
