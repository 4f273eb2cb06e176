"""aura.common.channels and aura.common.logs."""

import logging
import math
import time

import pytest

from aura.common import logs
from aura.common.channels import CHANNELS, PILOT_CHANNELS, SERVO_CHANNELS, channel, wrap_angle
from aura.common.logs import Throttled


def test_channels_speak_the_vehicles_mavlink_terms() -> None:
    assert channel("depth").as_mavlink(1.5) == pytest.approx(-1500.0)  # relative_alt, mm, positive up
    assert (channel("depth").mavlink_msg, channel("depth").field) == ("GLOBAL_POSITION_INT", "relative_alt")
    assert channel("heading").as_mavlink(-math.pi / 2) == pytest.approx(270.0)
    assert channel("battery_voltage").as_mavlink(15.9) == pytest.approx(15900.0)
    assert channel("vn").as_mavlink(0.5) == pytest.approx(50.0)
    assert [CHANNELS[s].field for s in SERVO_CHANNELS] == [f"servo{n}_raw" for n in range(1, 9)]
    # ArduSub's RC channels 1-6: pitch, roll, throttle, yaw, forward, lateral.
    assert [CHANNELS[p].field for p in PILOT_CHANNELS] == [f"chan{n}_raw" for n in range(1, 7)]
    assert PILOT_CHANNELS[2] == "pilot_throttle"
    assert all(CHANNELS[c].angle for c in ("roll", "pitch", "yaw", "heading"))
    with pytest.raises(ValueError, match="unknown channel"):
        channel("warp_speed")


@pytest.mark.parametrize(("x", "wrapped"), [(0.0, 0.0), (3 * math.pi / 2, -math.pi / 2),
                                             (-3 * math.pi / 2, math.pi / 2), (math.pi, -math.pi),
                                             (2 * math.pi + 0.1, 0.1)])
def test_wrap_angle(x: float, wrapped: float) -> None:
    assert wrap_angle(x) == pytest.approx(wrapped)
    assert -math.pi <= wrap_angle(x) < math.pi


def test_throttled_logs_once_then_a_summary(caplog: pytest.LogCaptureFixture, monkeypatch: pytest.MonkeyPatch) -> None:
    now = [100.0]
    monkeypatch.setattr(time, "monotonic", lambda: now[0])
    throttled = Throttled(logging.getLogger("test.throttle"), interval=30.0)
    with caplog.at_level(logging.WARNING, logger="test.throttle"):
        assert throttled.warning("crc", "bad CRC on %s", "link")
        assert not throttled.warning("crc", "bad CRC on %s", "link")
        assert not throttled.warning("crc", "bad CRC on %s", "link")
        assert throttled.warning("silent", "vehicle silent")  # another kind is not held back
        assert throttled.count("crc") == 2
        now[0] += 31.0
        assert throttled.warning("crc", "bad CRC on %s", "link")
        assert throttled.count("crc") == 0
    lines = [r.getMessage() for r in caplog.records if r.name == "test.throttle"]
    assert lines == ["bad CRC on link", "vehicle silent", "bad CRC on link (2 more like this since the last report)"]


def test_setup_logging_sets_level_and_format() -> None:
    root = logging.getLogger()
    saved = (root.level, list(root.handlers))
    try:
        logs.setup_logging("DEBUG")
        assert root.level == logging.DEBUG
        assert root.handlers and root.handlers[0].formatter is not None
        assert root.handlers[0].formatter._fmt == logs.FORMAT
    finally:
        for handler in list(root.handlers):
            root.removeHandler(handler)
        for handler in saved[1]:
            root.addHandler(handler)
        root.setLevel(saved[0])
