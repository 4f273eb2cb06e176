"""The pure helpers of bad input: the boot clock's verdicts and the malformed payload generators."""

import pytest

from aura.common.boot_clock import BootClock
from aura.common.keys import Keys
from aura.common.schemas import Anomaly, Diagnosis, DialogTurn, PayloadError, Telemetry, decode
from aura.lab.fakes.malformed import extreme, malformed, targets


def test_a_restart_needs_frames_that_go_on_and_a_heartbeat() -> None:
    clock = BootClock()
    assert clock.observe(100.0, 0.0) == "first"
    assert clock.observe(100.1, 0.1) == "current"
    assert clock.observe(99.0, 0.2) == "current"  # a little out of order
    # An autopilot that restarted: its frames go on from 2 s; the old clock is silent.
    verdicts = [clock.observe(2.0 + 0.1 * i, 3.0 + 0.1 * i) for i in range(6)]
    assert set(verdicts) == {"held"}  # no heartbeat yet
    clock.heartbeat()
    assert clock.observe(2.6, 3.6) == "new_segment" and clock.newest == pytest.approx(2.6) and clock.segments == 2


def test_old_frames_between_live_ones_never_restart_the_clock() -> None:
    clock = BootClock()
    clock.observe(100.0, 0.0)
    for i in range(1, 200):
        assert clock.observe(100.0 + 0.05 * i, 0.05 * i) == "current"
        clock.heartbeat()
        assert clock.observe(40.0 + 0.05 * i, 0.05 * i) == "held"  # a replay of a minute ago
    assert clock.segments == 1


def test_a_jump_far_ahead_is_held_unless_the_wall_clock_went_as_far() -> None:
    clock = BootClock()
    clock.observe(10.0, 0.0)
    assert clock.observe(3.4e6, 0.1) == "held"
    assert clock.observe(10.1, 0.1) == "current"
    assert clock.observe(400.0, 400.0) == "current"  # silent for 390 s of wall time: that far is plausible


@pytest.mark.parametrize("schema", [Telemetry, Anomaly, DialogTurn, Diagnosis])
def test_malformed_payloads_are_each_refused_and_extreme_ones_each_read(schema: type) -> None:
    bad = list(malformed(schema, 300, seed=3))
    assert len(bad) == 300 and len(set(bad)) > 200  # empty and no-map ones repeat
    for data in bad:
        with pytest.raises(PayloadError):
            decode(data, schema)
    assert bad == list(malformed(schema, 300, seed=3))  # the same for the same seed
    if schema in (Anomaly, Diagnosis):
        assert all(decode(data, schema) for data in extreme(schema, 20))


def test_every_service_that_reads_the_bus_has_its_targets() -> None:
    found = targets(Keys("aura"))
    assert set(found) == {"twin", "detector", "agent_a", "agent_b", "memory"}
    assert ("aura/diagnosis", Diagnosis) in found["memory"]
