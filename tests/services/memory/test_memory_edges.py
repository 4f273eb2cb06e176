"""Memory at its edges: what it archives it reads back (NaN included), no reserved label is learned, and a
storm of diagnoses queues a bounded number of pictures."""

import math
import threading
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

import msgspec
import pytest

from aura.common.bus import Inbox, Message
from aura.common.keys import Keys
from aura.common.schemas import Diagnosis, PayloadError, RootCause, decode, encode, to_builtins
from aura.services.memory.archive import Labels
from aura.services.memory.core import Memory
from aura.services.memory.service import PLOTS_WAITING, MemoryService


def test_a_diagnosis_with_nan_and_inf_is_archived_and_read_back(memory: Memory, make_diagnosis: Any) -> None:
    diagnosis = make_diagnosis(session="nan-1")
    diagnosis.anomaly.contributions = {"roll": math.nan, "depth": math.inf, "yaw": 0.5}
    diagnosis.anomaly.signature[0].observed = -math.inf
    diagnosis = decode(encode(diagnosis), Diagnosis)  # as it comes off the bus
    assert memory.on_diagnosis(diagnosis).stored
    record = memory.archive.read("nan-1")
    assert record is not None
    back = record.diagnosis.anomaly
    assert math.isnan(back.contributions["roll"]) and back.contributions["depth"] == math.inf
    assert back.signature[0].observed == -math.inf and back.contributions["yaw"] == 0.5
    assert memory.needs_plot("nan-1")  # readable, so the picture can still be recorded


def test_reserved_labels_are_never_taught(tmp_path: Any, make_diagnosis: Any) -> None:
    for label in ("false_alarm", "unknown"):
        raw = to_builtins(make_diagnosis(label="lost_weight", new=True, description="it was nothing"))
        raw["root_cause"]["label"] = label  # as a sender that builds its payloads by hand could
        with pytest.raises(PayloadError, match="AURA's own word"):
            decode(msgspec.msgpack.encode(raw), Diagnosis)
        with pytest.raises(ValueError, match="AURA's own word"):
            RootCause(label=label, text="x", new=True)
    labels = Labels(tmp_path / "labels.json")
    assert not labels.add("false_alarm", "nothing", "s", 1.0) and "false_alarm" not in labels


class _Bus:
    """What MemoryService asks of its bus: keys, a sequence, and somewhere to put acks."""

    def __init__(self) -> None:
        self.keys = Keys("aura")
        self.vehicle = "rov1"
        self.acks: list[Any] = []

    def next_seq(self) -> int:
        return len(self.acks) + 1

    def put(self, _key: str, payload: Any) -> None:
        self.acks.append(payload)


class _Painter(ThreadPoolExecutor):
    """A painter that counts what it is given and draws nothing until it is let go."""

    def __init__(self) -> None:
        super().__init__(max_workers=1)
        self.go = threading.Event()
        self.submitted = 0

    def submit(self, fn: Any, /, *args: Any, **kwargs: Any) -> "Future[Any]":
        self.submitted += 1
        return super().submit(lambda: (self.go.wait(10.0), None)[1])


def test_a_storm_of_diagnoses_queues_a_bounded_number_of_pictures(memory: Memory, make_diagnosis: Any) -> None:
    bus, painter = _Bus(), _Painter()
    service = MemoryService(bus, memory, Inbox(), painter)  # type: ignore[arg-type]
    try:
        for i in range(40):
            service.handle(Message("diagnosis", "aura/diagnosis", encode(make_diagnosis(session=f"storm-{i}"))))
        assert len(bus.acks) == 40 and all(a.stored for a in bus.acks)  # every one stored, none waiting
        assert painter.submitted == PLOTS_WAITING
    finally:
        painter.go.set()
        painter.shutdown(wait=True)


def test_memory_labels_shows_a_description_without_obeying_it(tmp_path: Any) -> None:
    from typer.testing import CliRunner

    from aura.services.memory.cli import app

    labels = Labels(tmp_path / "mem" / "labels.json")
    assert labels.add("lost_weight", "\x1b[2J\x1b]52;c;cm0gLXJm\x07weight gone" + "w" * 2000, "s\x1b[H", 1.0)
    result = CliRunner().invoke(app, ["labels", "--data-dir", str(tmp_path / "mem")])
    assert result.exit_code == 0, result.output
    assert "\x1b" not in result.output and "\x07" not in result.output
    assert "\\x1b[2J" in result.output and "weight gone" in result.output and "more characters" in result.output


def test_the_same_diagnosis_delivered_again_is_not_fitted_again(memory: Memory, make_diagnosis: Any) -> None:
    diagnosis = make_diagnosis(session="again-1")
    assert memory.on_diagnosis(diagnosis).stored
    fitted = memory.models()
    assert memory.on_diagnosis(diagnosis).stored  # a redelivery (the sender did not see the ack) is acked again
    assert memory.models() is fitted  # ... and leaves the cause models as they were, not refitted
    assert memory.on_diagnosis(make_diagnosis(session="again-2")).stored
    assert memory.models() is not fitted  # a new case is taken in
