"""The session archive and the learned labels: plain files in memory's data directory, written atomically.

One JSON file per session holds its full record: the raw telemetry windows (inside the anomaly), Agent A's
first characterisation, the transcript and the final diagnosis, and where its residual plot is once one is
drawn. A write goes to a temporary file that is synced and then renamed over the old one, so a crash or a
full disk leaves the previous record whole.
"""

import contextlib
import hashlib
import json
import os
import re
import tempfile
from pathlib import Path
from typing import ClassVar, Literal

import msgspec

from aura.common.schemas import RESERVED_LABELS, Diagnosis

Status = Literal["distilled", "false_alarm", "rejected", "unknown_cause"]
_SAFE = re.compile(r"[^A-Za-z0-9._-]")


class ArchiveError(OSError):
    """A record could not be written or read; the message says which file and why."""


class SessionRecord(msgspec.Struct, kw_only=True):
    SCHEMA: ClassVar[str] = "aura.session/1"
    schema: str = "aura.session/1"
    session: str
    vehicle: str
    t: float
    status: Status
    note: str = ""
    case_id: str | None = None
    plot_png: str | None = None  # the residual plot, relative to the archive folder, once one is drawn
    diagnosis: Diagnosis


class LearnedLabel(msgspec.Struct, kw_only=True):
    description: str
    session: str
    t: float


def encode_record(record: SessionRecord) -> bytes:
    """The record as JSON that keeps every number: a NaN or an infinity (a broken sensor's, a fuzzer's) is
    written as JSON's common extension NaN / Infinity, where plain JSON would write null, unreadable as a float."""
    return json.dumps(msgspec.to_builtins(record), ensure_ascii=False, allow_nan=True).encode()


def decode_record(data: bytes) -> SessionRecord:
    return msgspec.convert(json.loads(data), SessionRecord)


def write_atomic(path: Path, data: bytes) -> None:
    """Replace ``path`` with ``data`` in one step: the old file stays whole if anything fails."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    dir_fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)


def file_name(session: str) -> str:
    """A file name for any session id: readable where it can be, unique always."""
    safe = _SAFE.sub("_", session)[:80]
    if safe == session:
        return f"{safe}.json"
    digest = hashlib.sha256(session.encode()).hexdigest()[:12]
    return f"{safe}-{digest}.json"


class Archive:
    def __init__(self, folder: Path) -> None:
        self.folder = folder

    def path(self, session: str) -> Path:
        return self.folder / file_name(session)

    def write(self, record: SessionRecord) -> Path:
        path = self.path(record.session)
        try:
            write_atomic(path, encode_record(record))
        except OSError as exc:
            raise ArchiveError(exc.errno, f"could not archive session {record.session!r} in {path}: "
                                          f"{exc.strerror or exc}") from None
        return path

    def read(self, session: str) -> SessionRecord | None:
        path = self.path(session)
        try:
            return decode_record(path.read_bytes())
        except FileNotFoundError:
            return None
        except (OSError, ValueError, RecursionError, msgspec.DecodeError, msgspec.ValidationError) as exc:
            raise ArchiveError(f"session record {path} cannot be read: {exc}") from None

    def sessions(self) -> list[Path]:
        return sorted(self.folder.glob("*.json")) if self.folder.is_dir() else []


class Labels:
    """Causes an operator confirmed that the shipped taxonomy did not know, with their descriptions."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._labels: dict[str, LearnedLabel] = {}
        if path.exists():
            try:
                self._labels = msgspec.json.decode(path.read_bytes(), type=dict[str, LearnedLabel])
            except (OSError, msgspec.DecodeError, msgspec.ValidationError) as exc:
                raise ArchiveError(f"learned labels {path} cannot be read: {exc}") from None

    def __contains__(self, label: str) -> bool:
        return label in self._labels

    def items(self) -> dict[str, LearnedLabel]:
        return dict(self._labels)

    def add(self, label: str, description: str, session: str, t: float) -> bool:
        """Record a new label (True), or leave a known one as it was (False); a reserved one is never learned."""
        if label in self._labels or label in RESERVED_LABELS:
            return False
        updated = {**self._labels, label: LearnedLabel(description=description, session=session, t=t)}
        try:
            write_atomic(self.path, msgspec.json.encode(updated))
        except OSError as exc:
            raise ArchiveError(exc.errno, f"could not record label {label!r} in {self.path}: "
                                          f"{exc.strerror or exc}") from None
        self._labels = updated
        return True
