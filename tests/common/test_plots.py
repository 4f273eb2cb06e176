"""The anomaly picture: a real PNG with one panel per leading channel and MD² against the threshold."""

from pathlib import Path

import msgspec
import pytest

from aura.common.plots import render_anomaly, top_channels, trace_threshold
from aura.common.schemas import Anomaly, Reading, Telemetry, TracePoint


def sample(t: float, source: str, yaw_rate: float) -> Telemetry:
    reading = Reading(value=yaw_rate, msg="ATTITUDE", field="yawspeed", unit="rad/s")
    depth = Reading(value=5.0, msg="GLOBAL_POSITION_INT", field="relative_alt", unit="m")
    return Telemetry(t=t, source=source, values={"yaw_rate": reading, "depth": depth})  # type: ignore[arg-type]


def anomaly() -> Anomaly:
    times = [10 + 0.1 * i for i in range(40)]
    return Anomaly(
        id="a1", t=13.0, onset_t=12.0, detected_t=12.4, md2=80.0, threshold=30.0, dof=12, p_value=1e-9,
        contributions={"yaw_rate": 0.7, "depth": 0.2, "servo1": 0.1},
        trace=[TracePoint(t, 5.0 if t < 12 else 90.0) for t in times],
        window_real=[sample(t, "real", 0.0 if t < 12 else 0.4) for t in times],
        window_twin=[sample(t, "twin", 0.0) for t in times],
    )


def test_top_channels_are_ranked_by_share() -> None:
    assert top_channels(anomaly(), limit=2) == ["yaw_rate", "depth"]


def test_render_writes_a_png(tmp_path: Path) -> None:
    out = render_anomaly(anomaly(), tmp_path / "session" / "residuals.png")
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(data) > 5000  # panels were drawn, not an empty canvas
    assert not list(tmp_path.rglob("*.partial"))


def test_a_hold_event_is_not_drawn_against_a_threshold_of_another_scale(tmp_path: Path) -> None:
    held = msgspec.structs.replace(anomaly(), test="hold", md2=40.0, threshold=36.8, dof=2)
    assert trace_threshold(anomaly()) == 30.0
    assert trace_threshold(held) is None  # the trace is the residual's MD²; 36.8 is the hold test's
    assert render_anomaly(held, tmp_path / "held.png").read_bytes()[:4] == b"\x89PNG"


def test_without_matplotlib_a_picture_is_refused_with_how_to_add_it(tmp_path: Path,
                                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    from aura.common import plots

    monkeypatch.setattr(plots, "available", lambda: False)
    with pytest.raises(plots.PlotsUnavailableError, match=r"pip install 'aura-rov\[plots\]'"):
        plots.render_anomaly(anomaly(), tmp_path / "a.png")
    assert not (tmp_path / "a.png").exists()


def _rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    raise AssertionError("no VmRSS")


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="resident memory read from /proc")
def test_pictures_after_the_first_do_not_grow_the_process(tmp_path: Path) -> None:
    from aura.common import heap

    if not heap.available():
        pytest.skip("not glibc: the heap is the allocator's own business")
    for i in range(2):  # matplotlib, its fonts and caches: loaded once
        render_anomaly(anomaly(), tmp_path / f"warm{i}.png")
    before = _rss_mb()
    for i in range(8):
        render_anomaly(anomaly(), tmp_path / f"{i}.png")
    # without the trim glibc kept each figure's freed buffers: +10 MB over the 2nd to 5th pictures
    assert _rss_mb() - before < 4.0
