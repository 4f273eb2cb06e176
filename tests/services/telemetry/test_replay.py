"""A real ArduSub log (../shared/data/ardusub/small.tlog) and damaged logs, through the reader and assembler."""

import logging
import queue
import random
import threading
from pathlib import Path
from typing import Any

import pytest

from aura.common.schemas import Telemetry
from aura.services.telemetry.assembler import Assembler
from aura.services.telemetry.config import TelemetrySettings
from aura.services.telemetry.service import _END, LinkError, Reader, open_link

# The real ArduSub log beside the checkout (../shared), wherever the checkout is.
SMALL = next((p for p in (Path(__file__).resolve().parents[4] / "shared/data/ardusub/small.tlog",
                          Path("/work/shared/data/ardusub/small.tlog")) if p.is_file()),
             Path("/work/shared/data/ardusub/small.tlog"))
needs_log = pytest.mark.skipif(not SMALL.is_file(), reason="the shared ArduSub log is not on this machine")


def replay(path: Path) -> tuple[Assembler, list[Telemetry]]:
    settings = TelemetrySettings(mavlink=str(path), replay_speed="max")
    conn = open_link(settings)
    out: queue.Queue[Any] = queue.Queue(maxsize=100_000)
    reader = Reader(conn, out, threading.Event(), replay=True, speed=None)
    try:
        reader.run()  # in this thread: it returns at the end of the log
    finally:
        conn.close()
    asm = Assembler(settings)
    samples = []
    while (item := out.get_nowait()) is not _END:
        msg, wall = item
        asm.update_link(wall)
        asm.feed(msg, wall)
        samples += asm.samples()
    return asm, samples


@pytest.fixture(scope="module")
def small() -> tuple[Assembler, list[Telemetry]]:
    return replay(SMALL)


@needs_log
def test_real_ardusub_log_gives_steady_samples(small: tuple[Assembler, list[Telemetry]]) -> None:
    asm, samples = small
    assert asm.counts["bad_data"] == 4  # the log's own bad CRCs, from a companion computer's camera
    span = samples[-1].t - samples[0].t
    assert len(samples) == pytest.approx(span * 10 + 1, abs=2)
    assert all(s.frame == "vectored_6dof" for s in samples)  # said once at boot, before the heartbeat
    assert {s.mode for s in samples} == {"MANUAL"}
    assert all(r.age <= asm.settings.max_age for s in samples for r in s.values.values())


@needs_log
def test_real_log_values_and_sources(small: tuple[Assembler, list[Telemetry]]) -> None:
    _, samples = small
    late = samples[-50]
    assert {f"servo{n}" for n in range(1, 9)} <= set(late.values)
    assert late.values["roll"].age < 0.1  # ATTITUDE at about 20 Hz
    assert late.values["servo1"].age < 0.6  # SERVO_OUTPUT_RAW at about 2 Hz
    assert late.values["depth"].msg == "GLOBAL_POSITION_INT"
    assert abs(late.values["depth"].value) < 2.0  # at the surface
    # The ground station's MANUAL_CONTROL is in the log's last minute: the pilot's commands come from it.
    assert late.values["pilot_forward"].msg == "MANUAL_CONTROL"
    early = samples[100]
    assert early.values["pilot_forward"].msg == "RC_CHANNELS"
    texts = {st.text for s in samples for st in s.statustext}
    assert any(text.startswith("ArduSub V4.1") for text in texts)


def test_truncated_log_says_so_and_keeps_what_it_has(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    if not SMALL.is_file():
        pytest.skip("the shared ArduSub log is not on this machine")
    cut = tmp_path / "cut.tlog"
    cut.write_bytes(SMALL.read_bytes()[:200_001])
    with caplog.at_level(logging.WARNING, logger="aura.telemetry"):
        _, samples = replay(cut)
    assert samples
    assert len([r for r in caplog.records if "truncated" in r.message]) == 1


def test_corrupt_log_is_read_past(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    if not SMALL.is_file():
        pytest.skip("the shared ArduSub log is not on this machine")
    data = bytearray(SMALL.read_bytes()[:300_000])
    rng = random.Random(7)
    for _ in range(300):
        data[rng.randrange(len(data))] = rng.randrange(256)
    bad = tmp_path / "bad.tlog"
    bad.write_bytes(bytes(data))
    with caplog.at_level(logging.WARNING, logger="aura.telemetry"):
        asm, samples = replay(bad)
    assert asm.counts["bad_data"] > 10
    assert len(samples) > 50
    corrupt_lines = [r for r in caplog.records if "corrupt" in r.message]
    assert len(corrupt_lines) == 1  # one clear line, not one per packet


def test_empty_log(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    empty = tmp_path / "empty.tlog"
    empty.write_bytes(b"\x00\x05")
    with caplog.at_level(logging.WARNING, logger="aura.telemetry"):
        asm, samples = replay(empty)
    assert samples == [] and asm.counts["messages"] == 0
    assert any("no MAVLink message" in r.message for r in caplog.records)


def test_missing_log_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(LinkError, match="no such telemetry log"):
        open_link(TelemetrySettings(mavlink=str(tmp_path / "nope.tlog")))
