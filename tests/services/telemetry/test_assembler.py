"""Assembler: MAVLink messages in (real bytes from the simulated vehicle), aura.telemetry/1 samples out."""

import itertools
import logging
import math
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from aura.common.schemas import Telemetry, decode, encode
from aura.services.telemetry.assembler import Assembler
from aura.services.telemetry.config import TelemetrySettings
from aura.sim.simulation import Simulation
from aura.sim.vehicle_link import VehicleLink


class Feed:
    """A simulated vehicle on a wire: its bytes parsed as the telemetry service parses them."""

    def __init__(self, params: str = "bluerov2", pilot: str | None = "hover", **settings: Any) -> None:
        self.link = VehicleLink(Simulation(params, pilot=pilot, seed=5))
        self.asm = Assembler(TelemetrySettings(**settings), vehicle="rov7")
        self.parser = mavlink.MAVLink(None)
        self.wall = 1000.0
        self.samples: list[Telemetry] = []

    def run(self, seconds: float) -> list[Telemetry]:
        out = []
        for _ in range(round(seconds / self.link.sim.dt)):
            self.wall += self.link.sim.dt
            for msg in self.link.step():
                self.asm.feed(self.parser.parse_char(self.link.encode(msg)), self.wall)
                out += self.asm.samples()
        self.samples += out
        return out

    def inject(self, msg: Any, system: int = 255, component: int = 190) -> None:
        mav = mavlink.MAVLink(None, srcSystem=system, srcComponent=component)
        self.asm.feed(self.parser.parse_char(msg.pack(mav)), self.wall)


def test_samples_on_vehicle_time_at_the_steady_rate() -> None:
    feed = Feed()
    samples = feed.run(5.0)
    times = [s.t for s in samples]
    assert len(samples) >= 45
    gaps = {round(b - a, 6) for a, b in itertools.pairwise(times)}
    assert gaps == {0.1}
    assert all(math.isclose(t * 10, round(t * 10), abs_tol=1e-9) for t in times)
    assert [s.seq for s in samples] == list(range(1, len(samples) + 1))


def test_sample_carries_what_the_vehicle_sent() -> None:
    feed = Feed(params="heavy_vonbenzon2022", pilot="descend")
    sample = feed.run(3.0)[-1]
    last = feed.link.last
    assert last is not None
    assert sample.vehicle == "rov7" and sample.source == "real"
    assert (sample.mode, sample.mode_number, sample.armed) == ("ALT_HOLD", 2, True)
    assert sample.frame == "vectored_6dof"  # from ArduPilot's "Frame: ..." at boot
    assert sample.link == "ok"
    roll = sample.values["roll"]
    assert (roll.msg, roll.field, roll.unit) == ("ATTITUDE", "roll", "rad")
    # ATTITUDE at 8 Hz: the newest is at most one period old and matches the vehicle's measurement then.
    assert 0.0 <= roll.age <= 0.125 + 1e-9
    assert set(sample.values) >= {"roll", "pitch", "yaw", "heading", "depth", "climb", "vn", "battery_voltage",
                                  *(f"servo{n}" for n in range(1, 9)), "pilot_throttle", "pilot_forward"}
    depth = sample.values["depth"]
    assert depth.unit == "m" and depth.msg == "GLOBAL_POSITION_INT" and 3.0 < depth.value < 8.0
    assert sample.values["heading"].value == pytest.approx(math.radians(round(math.degrees(last.measured.heading))
                                                                        % 360), abs=0.05)
    assert sample.values["servo1"].value == pytest.approx(round(last.servo[0]), abs=80)
    assert sample.statustext and sample.statustext[0].text.startswith("ArduSub")
    assert decode(encode(sample), Telemetry) == sample


def test_a_sample_holds_every_message_sent_at_its_tick_however_the_reads_are_paced() -> None:
    def flown(read_after_each_message: bool) -> list[Telemetry]:
        link = VehicleLink(Simulation("bluerov2", pilot="transit", seed=5))
        link.handle(mavlink.MAVLink(None).parse_char(mavlink.MAVLink_request_data_stream_message(1, 1, 0, 10, 1)
                                                     .pack(mavlink.MAVLink(None, srcSystem=255, srcComponent=190))))
        asm, parser, out = Assembler(), mavlink.MAVLink(None), []
        for _ in range(round(3.0 / link.sim.dt)):
            for msg in link.step():
                asm.feed(parser.parse_char(link.encode(msg)), link.sim.t)
                if read_after_each_message:
                    out += asm.samples()
            out += asm.samples()
        return out

    each, per_step = flown(True), flown(False)
    assert [encode(s) for s in each] == [encode(s) for s in per_step]
    late = each[-1]
    for channel in ("roll", "vn", "servo1", "pilot_throttle", "battery_current"):  # all 10 Hz, all sent at the tick
        assert late.values[channel].age == pytest.approx(0.0, abs=1e-9), channel


def test_values_never_seen_are_absent() -> None:
    feed = Feed(params="bluerov2")
    feed.link.intervals[mavlink.MAVLINK_MSG_ID_SYS_STATUS] = None  # the vehicle never sends it
    first = feed.run(0.2)[0]
    assert first.t == 0.0 and "roll" in first.values  # the first tick holds every message sent at it
    assert "battery_voltage" not in first.values
    later = feed.run(2.0)[-1]
    assert "battery_voltage" not in later.values
    assert {"servo1", "servo6"} <= set(later.values)
    assert "servo7" not in later.values and "servo8" not in later.values  # 6 thrusters: no pulse on 7, 8


def test_battery_current_in_amps_and_absent_without_a_current_sensor() -> None:
    feed = Feed(pilot=None)
    feed.link.sim.command(rc=(1500, 1500, 1500, 1500, 1800, 1500))  # full ahead
    sample = feed.run(3.0)[-1]
    current = sample.values["battery_current"]
    assert (current.msg, current.field, current.unit) == ("SYS_STATUS", "current_battery", "A")
    last = feed.link.last
    assert last is not None and last.current > 1.0  # the thrusters are working
    assert current.value == pytest.approx(last.measured.current, abs=0.6)  # one SYS_STATUS period old at most
    # A vehicle without a power sense module sends -1: no current, the voltage still.
    bare = Feed()
    bare.link.intervals[mavlink.MAVLINK_MSG_ID_SYS_STATUS] = None
    bare.run(1.0)
    no_sensor = mavlink.MAVLink_sys_status_message(0, 0, 0, 250, 15800, -1, -1, 0, 0, 0, 0, 0, 0)
    bare.inject(no_sensor, system=1, component=1)
    later = bare.run(0.5)[-1]
    assert later.values["battery_voltage"].value == pytest.approx(15.8)
    assert "battery_current" not in later.values


def test_pilot_commands_from_manual_control_when_fresh_else_rc_channels() -> None:
    feed = Feed(pilot=None)
    feed.run(1.0)
    before = feed.run(1.0)[-1].values["pilot_forward"]
    assert before.msg == "RC_CHANNELS" and before.value == 1500.0
    feed.inject(mavlink.MAVLink_manual_control_message(1, 1000, -1000, 500, 0, 0))
    feed.link.handle(mavlink.MAVLink(None).parse_char(
        mavlink.MAVLink_manual_control_message(1, 1000, -1000, 500, 0, 0).pack(mavlink.MAVLink(None, 255, 190))))
    sample = feed.run(0.5)[-1]
    forward, lateral = sample.values["pilot_forward"], sample.values["pilot_lateral"]
    assert (forward.msg, forward.field, forward.value) == ("MANUAL_CONTROL", "x", 1700.0)
    assert (lateral.field, lateral.value) == ("y", 1300.0)
    sample = feed.run(1.0)[-1]  # the GCS stopped sending: back to RC_CHANNELS, which kept the sticks
    assert sample.values["pilot_forward"].msg == "RC_CHANNELS"
    assert sample.values["pilot_forward"].value == 1700.0


def test_manual_control_from_another_system_is_not_the_pilot() -> None:
    feed = Feed()
    feed.run(1.0)
    feed.inject(mavlink.MAVLink_manual_control_message(1, 1000, 0, 500, 0, 0), system=42)
    assert feed.run(0.2)[-1].values["pilot_forward"].msg == "RC_CHANNELS"


def test_bad_data_and_unknown_messages_are_counted_and_logged_once(caplog: pytest.LogCaptureFixture) -> None:
    feed = Feed()
    feed.run(1.0)
    packet = bytearray(mavlink.MAVLink_attitude_message(1, 0, 0, 0, 0, 0, 0).pack(mavlink.MAVLink(None, 1, 1)))
    packet[-1] ^= 0xFF  # a bad CRC
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    with caplog.at_level(logging.WARNING, logger="aura.telemetry"):
        for _ in range(50):
            bad = parser.parse_char(bytes(packet))
            assert bad.get_type() == "BAD_DATA"
            feed.asm.feed(bad, feed.wall)
        unknown = bytearray(b"\xfd\x02\x00\x00\x00\x01\x01\x39\x30\x00\x01\x02")  # msg id 12345
        unknown += b"\x00\x00"
        for _ in range(3):
            msg = parser.parse_char(bytes(unknown))
            if msg is not None:
                feed.asm.feed(msg, feed.wall)
    assert feed.asm.counts["bad_data"] >= 50
    assert len([r for r in caplog.records if "corrupt" in r.message]) == 1
    assert feed.run(0.5)  # still publishing


def test_a_vehicle_that_is_not_a_submarine(caplog: pytest.LogCaptureFixture) -> None:
    asm = Assembler()
    copter = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                               0, 0, 4, 3)
    parser = mavlink.MAVLink(None)
    with caplog.at_level(logging.WARNING, logger="aura.telemetry"):
        for i in range(5):
            asm.feed(parser.parse_char(copter.pack(mavlink.MAVLink(None, 1, 1))), float(i))
            att = mavlink.MAVLink_attitude_message(1000 * i, 0.1, 0, 0, 0, 0, 0)
            asm.feed(parser.parse_char(att.pack(mavlink.MAVLink(None, 1, 1))), float(i))
    assert asm.system is None and asm.sample(1.0) is None and asm.samples() == []
    assert len([r for r in caplog.records if "not a submarine" in r.message]) == 1


def test_silence_is_reported_once_and_the_link_resumes(caplog: pytest.LogCaptureFixture) -> None:
    feed = Feed(silent_after=2.0)
    feed.run(1.0)
    wall = feed.wall
    assert not feed.asm.update_link(wall + 1.0)
    with caplog.at_level(logging.INFO, logger="aura.telemetry"):
        assert feed.asm.update_link(wall + 2.5)
        assert not feed.asm.update_link(wall + 3.0)
        t = feed.asm.silent_time()
        assert t is not None
        silent = feed.asm.sample(t)
        assert silent is not None and silent.link == "silent"
        feed.wall += 10.0
        resumed = feed.run(0.5)
    assert resumed[-1].link == "ok"
    assert resumed[0].t > silent.t
    assert any("fell silent" in r.message for r in caplog.records)
    assert any("back after" in r.message for r in caplog.records)


def test_a_frame_with_a_non_finite_value_is_rejected_whole() -> None:
    feed = Feed()
    feed.run(1.0)
    clock = feed.asm.clock
    assert clock is not None
    pitch = feed.asm.sample(clock)
    assert pitch is not None
    att = mavlink.MAVLink_attitude_message(round(clock * 1000) + 20, math.nan, 0.1, 0, 0, 0, 0)
    feed.inject(att, system=1, component=1)
    assert feed.asm.clock == clock  # nor does its time move the clock
    sample = feed.asm.sample(clock + 0.02)
    assert sample is not None
    assert math.isfinite(sample.values["roll"].value)
    assert sample.values["pitch"].value == pitch.values["pitch"].value != pytest.approx(0.1)
    assert feed.asm.counts["bad_frame"] == 1


def test_a_reboot_starts_afresh() -> None:
    feed = Feed()
    feed.run(8.0)
    asm = feed.asm
    # The autopilot restarts: silent for a moment, then a vehicle from its boot, heartbeats and all.
    feed.wall += 3.0
    feed.link = VehicleLink(Simulation("bluerov2", pilot="hover", seed=6))
    feed.run(0.4)
    assert asm.counts["reboots"] == 0  # not on one frame's word: on frames that go on, with a heartbeat
    after = feed.run(2.0)
    assert asm.counts["reboots"] == 1
    assert asm.clock is not None and asm.clock < 3.0
    assert after and after[0].t < 3.0 and all(a.t < b.t for a, b in itertools.pairwise(after))


def test_a_long_gap_does_not_replay_every_tick() -> None:
    feed = Feed()
    feed.run(1.0)
    clock = feed.asm.clock
    assert clock is not None
    feed.asm.samples()
    feed.inject(mavlink.MAVLink_attitude_message(round((clock + 60.0) * 1000), 0, 0, 0, 0, 0, 0), 1, 1)
    assert all(s.t <= clock for s in feed.asm.samples())  # at most the tick at the old clock, nothing after it
    feed.inject(mavlink.MAVLink_attitude_message(round((clock + 60.25) * 1000), 0, 0, 0, 0, 0, 0), 1, 1)
    ticks = [round(s.t * 10) for s in feed.asm.samples()]  # then every tick of the new time, from where it began
    assert ticks == list(range(math.ceil((clock + 60.0) * 10 - 1e-6), math.floor((clock + 60.25) * 10 - 1e-6) + 1))


@pytest.mark.parametrize(("msg", "why"), [
    (mavlink.MAVLink_attitude_message(0, 1e38, 0, 0, 0, 0, 0), "roll"),
    (mavlink.MAVLink_attitude_message(0, 0.0, 0, 0, 0, 0, math.inf), "yaw_rate"),
    (mavlink.MAVLink_attitude_message(0, 45.0, 0, 0, 0, 0, 0), "roll"),  # degrees in a radian field
    (mavlink.MAVLink_global_position_int_message(0, 0, 0, 0, -1_000_000_000, 0, 0, 0, 0), "depth"),  # 1e6 m
    (mavlink.MAVLink_servo_output_raw_message(0, 0, 1500, 1500, 1500, 60000, 1500, 1500, 1500, 1500), "servo4"),
    (mavlink.MAVLink_servo_output_raw_message(0, 0, 1500, 500, 1500, 1500, 1500, 1500, 1500, 1500), "servo2"),
    (mavlink.MAVLink_vfr_hud_message(0.0, 0.0, 400, 50, 0.0, 0.0), "heading"),  # 400 degrees
    (mavlink.MAVLink_vfr_hud_message(0.0, 120.0, 90, 50, 0.0, 0.0), "groundspeed"),
    (mavlink.MAVLink_sys_status_message(0, 0, 0, 500, 16, 100, 50, 0, 0, 0, 0, 0, 0), "battery_voltage"),  # V as mV
])
def test_a_frame_no_vehicle_can_send_is_counted_not_a_sample(msg: Any, why: str) -> None:
    feed = Feed()
    feed.run(2.0)
    clock = feed.asm.clock
    assert clock is not None
    before = feed.asm.sample(clock)
    assert before is not None
    if hasattr(msg, "time_boot_ms"):
        msg.time_boot_ms = round(clock * 1000) + 30
    feed.inject(msg, system=1, component=1)
    assert feed.asm.counts["bad_frame"] == 1
    assert feed.asm.clock == clock
    after = feed.asm.sample(clock)
    assert after is not None
    assert {k: v.value for k, v in after.values.items()} == {k: v.value for k, v in before.values.items()}
    assert why in feed.asm.values_seen(clock) or why not in before.values


def test_replayed_frames_with_an_older_clock_never_reset_it(caplog: pytest.LogCaptureFixture) -> None:
    feed = Feed(pilot="transit")
    feed.run(8.0)
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)  # CRC-valid frames, as the vehicle sent them
    samples: list[Telemetry] = []
    with caplog.at_level(logging.WARNING, logger="aura.telemetry"):
        for step in range(200):
            samples += feed.run(0.05)
            # A frame from 6 s ago with a marker roll, and now and then a replayed heartbeat too.
            clock = feed.asm.clock
            assert clock is not None
            old = mavlink.MAVLink_attitude_message(round((clock - 6.0) * 1000) + step, 1.234, 0, 0, 0, 0, 0)
            feed.asm.feed(feed.parser.parse_char(old.pack(mav)), feed.wall)
            if step % 10 == 0:
                hb = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_SUBMARINE, 3, 209, 19, 4, 3)
                feed.asm.feed(feed.parser.parse_char(hb.pack(mav)), feed.wall)
            samples += feed.asm.samples()
    assert feed.asm.counts["reboots"] == 0
    assert feed.asm.counts["off_clock"] == 200
    assert samples and all(a.t < b.t for a, b in itertools.pairwise(samples))
    assert all(s.values["roll"].value != pytest.approx(1.234) for s in samples)
    assert not any("went back" in r.message for r in caplog.records)
    assert len([r for r in caplog.records if "time_boot_ms" in r.message]) == 1  # one line, throttled


def test_a_clock_jumping_far_ahead_and_back_moves_nothing() -> None:
    feed = Feed()
    feed.run(3.0)
    clock = feed.asm.clock
    assert clock is not None
    feed.inject(mavlink.MAVLink_attitude_message(3_400_000_000, 0.2, 0, 0, 0, 0, 0), system=1, component=1)
    assert feed.asm.clock == clock
    samples = feed.run(3.0)
    assert all(s.t < clock + 3.5 for s in samples)
    assert all(a.t < b.t for a, b in itertools.pairwise(samples))
    assert feed.asm.counts["off_clock"] == 1 and feed.asm.counts["reboots"] == 0


def test_other_systems_and_components_are_ignored() -> None:
    feed = Feed(pilot="hover")
    feed.run(2.0)
    clock = feed.asm.clock
    assert clock is not None
    ignored = feed.asm.counts["ignored"]
    # Another submarine (system 2), and another component of the vehicle claiming to be its autopilot.
    for system, component in ((2, 1), (1, 42)):
        feed.inject(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_SUBMARINE, 3, 1, 0, 4, 3), system, component)
        feed.inject(mavlink.MAVLink_attitude_message(round(clock * 1000) + 40, 0.7, 0, 0, 0, 0, 0), system, component)
    assert feed.asm.counts["ignored"] == ignored + 4
    assert (feed.asm.mode, feed.asm.armed, feed.asm.system) == ("ALT_HOLD", True, 1)
    sample = feed.asm.sample(clock + 0.04)
    assert sample is not None and sample.values["roll"].value != pytest.approx(0.7)
