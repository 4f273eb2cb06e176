"""The bus adapter: pure Handler tests, and `aura detector` as a real process with Zenoh on loopback."""

import contextlib
import os
import signal
import subprocess
import sys
import time
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path

import msgspec
import numpy as np
import pytest

from aura.common.bus import Inbox, Message, free_port, open_bus
from aura.common.config import BusConfig
from aura.common.schemas import Anomaly, Control, decode, encode
from aura.services.detector.config import DetectorSettings
from aura.services.detector.detector import Detector
from aura.services.detector.residuals import default_channels
from aura.services.detector.service import Handler

CH = default_channels("vectored")
DT = 0.1


def handler(model, **kw) -> tuple[Handler, list[Anomaly]]:
    got: list[Anomaly] = []
    det = Detector(model, DetectorSettings(settling_s=0.0, **kw))
    return Handler(det, got.append), got


def msg(tag: str, payload: bytes) -> Message:
    return Message(tag, f"aura/{tag}", payload)


def test_pairs_in_either_order_raise_one_event(model, make_pair) -> None:
    h, got = handler(model)
    shift = np.zeros(len(CH))
    shift[CH.index("depth")] = 1.0
    for i in range(30):
        real, twin = make_pair(i * DT, shift if i >= 10 else None)
        first, second = ((twin, "twin"), (real, "real")) if i % 2 else ((real, "real"), (twin, "twin"))
        h(msg(first[1], encode(first[0])))
        h(msg(second[1], encode(second[0])))
    assert h.stats["pairs"] == 30
    assert len(got) == 1
    assert got[0].onset_t == pytest.approx(1.0)
    assert max(got[0].contributions, key=got[0].contributions.get) == "depth"
    # the event payload survives the wire
    again = decode(encode(got[0]), Anomaly)
    assert again.id == got[0].id and again.signature


def test_bad_input_is_counted_and_survived(model, make_pair, caplog) -> None:
    h, got = handler(model, partner_timeout_s=0.3)
    _, twin = make_pair(0.0)
    h(msg("real", b"\x93garbage"))
    h(msg("real", encode(twin)))  # a twin sample on the real key
    h(msg("control", encode(Control(command="false_alarm", anomaly_id="nope"))))
    h(msg("control", b"not msgpack"))
    h(msg("twin", encode(twin)))  # no real partner ever comes
    for i in range(1, 10):
        r, _ = make_pair(i * DT)
        h(msg("real", encode(r)))  # no twin partners either
    assert h.stats["unpaired:real"] == 0  # a twin may only be behind
    h.tick(time.monotonic() + 1.0)  # but this one has been silent longer than partner_timeout_s
    assert h.stats["bad:payload"] == 1
    assert h.stats["bad:source"] == 1
    assert h.stats["bad:control_id"] == 1 and h.stats["bad:control"] == 1
    assert h.stats["unpaired:twin"] == 1
    assert h.stats["unpaired:real"] >= 5
    assert got == []
    assert "unknown event" in caplog.text
    assert h.detector.updates == 0
    assert any(g.reason == "no_partner" for g in h.detector.gates_since(0.0))


def test_nominal_marks_reach_the_detector(model, make_pair) -> None:
    h, _ = handler(model)
    h(msg("control", encode(Control(command="nominal", nominal=True))))
    assert h.detector.nominal
    for i in range(20):
        real, twin = make_pair(i * DT)
        h(msg("real", encode(real)))
        h(msg("twin", encode(twin)))
    assert h.detector.updates > 0


# --- a real process ----------------------------------------------------------------------------------

DEADLINE = 30.0


def wait_for(condition: Callable[[], bool], what: str) -> None:
    end = time.monotonic() + DEADLINE
    while not condition():
        if time.monotonic() > end:
            pytest.fail(f"gave up waiting for {what}")
        time.sleep(0.05)


@contextlib.contextmanager
def detector_process(tmp: Path, port: int, root: str, model_file: Path) -> Iterator[subprocess.Popen[bytes]]:
    env = {**os.environ, "AURA_BUS__ROOT": root, "AURA_DETECTOR__SETTLING_S": "0"}
    env.pop("AURA_CONFIG", None)
    with (tmp / "detector.log").open("ab") as log:
        proc = subprocess.Popen(
            [sys.executable, "-m", "aura", "detector", "--listen", f"tcp/127.0.0.1:{port}", "--model",
             str(model_file), "--state-file", str(tmp / "state.json"), "--log-level", "DEBUG"],
            stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True)
    try:
        yield proc
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGTERM)
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(timeout=5)


@pytest.mark.integration
def test_detector_process_publishes_anomalies_and_keeps_its_state(tmp_path: Path, model, make_pair) -> None:
    model_file = tmp_path / "model.json"
    model.save(model_file)
    port = free_port()
    root = f"test{uuid.uuid4().hex[:8]}"
    config = BusConfig(connect=[f"tcp/127.0.0.1:{port}"], root=root)
    with detector_process(tmp_path, port, root, model_file) as proc, open_bus(config, "operator") as bus:
        wait_for(lambda: proc.poll() is None and "detector" in bus.alive(timeout=0.5), "the detector's token")
        inbox = Inbox()
        bus.subscribe(bus.keys.anomaly, inbox)
        time.sleep(0.2)  # let the subscription reach the peer; correctness does not depend on it
        bus.put(bus.keys.detector_control, Control(command="nominal", nominal=True))
        shift = np.zeros(len(CH))
        shift[CH.index("vn")] = 1.5
        anomalies: list[Anomaly] = []
        i = 0

        def one_more() -> bool:
            nonlocal i
            real, twin = make_pair(i * DT, shift if i >= 40 else None)
            bus.put(bus.keys.telemetry_real, real)
            bus.put(bus.keys.telemetry_twin, twin)
            i += 1
            got = inbox.get(timeout=0.01)
            if got is not None:
                anomalies.append(decode(got.payload, Anomaly))
            return bool(anomalies)

        wait_for(one_more, "an anomaly on <root>/anomaly")
        ev = anomalies[0]
        assert ev.onset_t >= 40 * DT
        assert any(e.mavlink_msg == "GLOBAL_POSITION_INT" and e.field == "vx" for e in ev.signature)
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(timeout=DEADLINE)
    state = msgspec.json.decode((tmp_path / "state.json").read_bytes())
    assert state["nominal"] is True and state["updates"] > 0
    assert state["events"][0]["id"] == ev.id
