"""VehicleLink: an ArduSub-like MAVLink endpoint around the vehicle model, checked through real bytes."""

from collections import Counter
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from aura.sim.simulation import Simulation
from aura.sim.vehicle_link import VehicleLink

GCS = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)


def make_link(pilot: str | None = "hover", params: str = "bluerov2") -> VehicleLink:
    return VehicleLink(Simulation(params, pilot=pilot, seed=3))


def run(link: VehicleLink, seconds: float) -> list[Any]:
    """The messages of `seconds` of vehicle time, as a ground station parses them off the wire."""
    parser = mavlink.MAVLink(None)
    out = []
    for _ in range(round(seconds / link.sim.dt)):
        for msg in link.step():
            parsed = parser.parse_char(link.encode(msg))
            assert parsed is not None
            out.append(parsed)
    return out


def from_gcs(msg: Any) -> Any:
    """A message as the link receives it: packed by a ground station (system 255) and parsed back."""
    return mavlink.MAVLink(None).parse_char(msg.pack(GCS))


def command(cmd: int, *params: float) -> Any:
    p = [*params, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0][:7]
    return from_gcs(mavlink.MAVLink_command_long_message(1, 1, cmd, 0, *p))


def of(msgs: list[Any], kind: str) -> list[Any]:
    return [m for m in msgs if m.get_type() == kind]


def test_identity_is_an_ardusub_submarine_in_mavlink2() -> None:
    link = make_link()
    msg = link.step()[0]
    raw = link.encode(msg)
    assert raw[0] == 0xFD  # MAVLink 2
    beats = of(run(link, 2.0), "HEARTBEAT")
    assert beats
    hb = beats[-1]
    assert (hb.type, hb.autopilot) == (mavlink.MAV_TYPE_SUBMARINE, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA)
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 1)
    assert hb.custom_mode == 2  # the hover profile flies ALT_HOLD
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED


def test_default_rates_are_ardusubs() -> None:
    counts = Counter(m.get_type() for m in run(make_link(), 10.0))
    assert 75 <= counts["ATTITUDE"] <= 85  # about 8 Hz
    assert 75 <= counts["VFR_HUD"] <= 85
    assert 23 <= counts["GLOBAL_POSITION_INT"] <= 27  # 2.5 Hz
    assert 15 <= counts["SERVO_OUTPUT_RAW"] <= 19  # about 1.7 Hz
    assert 15 <= counts["SCALED_PRESSURE2"] <= 19
    assert 9 <= counts["HEARTBEAT"] <= 11
    assert {"RC_CHANNELS", "SYS_STATUS", "STATUSTEXT", "NAMED_VALUE_FLOAT"} <= set(counts)


def test_set_message_interval_and_request_data_stream() -> None:
    link = make_link()
    link.handle(command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, 50_000))
    link.handle(command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_VFR_HUD, -1))
    msgs = run(link, 4.0)
    acks = of(msgs, "COMMAND_ACK")
    assert [a.result for a in acks] == [mavlink.MAV_RESULT_ACCEPTED] * 2
    counts = Counter(m.get_type() for m in msgs)
    assert 78 <= counts["SERVO_OUTPUT_RAW"] <= 82  # 20 Hz
    assert counts["VFR_HUD"] == 0
    link.handle(from_gcs(mavlink.MAVLink_request_data_stream_message(1, 1, 0, 10, 1)))
    counts = Counter(m.get_type() for m in run(link, 4.0))
    assert 38 <= counts["ATTITUDE"] <= 42 and 38 <= counts["VFR_HUD"] <= 42  # all streams at 10 Hz
    link.handle(from_gcs(mavlink.MAVLink_request_data_stream_message(1, 1, 10, 10, 0)))  # stop EXTRA1
    counts = Counter(m.get_type() for m in run(link, 2.0))
    assert counts["ATTITUDE"] == 0 and counts["VFR_HUD"] > 0 and counts["HEARTBEAT"] > 0


@pytest.mark.parametrize("request_kind", ["interval", "data_stream"])
def test_a_stream_asked_for_keeps_the_same_phase_however_late_the_request(request_kind: str) -> None:
    def request() -> Any:
        if request_kind == "interval":
            return command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE, 100_000)
        return from_gcs(mavlink.MAVLink_request_data_stream_message(1, 1, 0, 10, 1))

    def attitudes_after_asking_at(seconds: float) -> list[tuple[int, float]]:
        link = make_link()
        run(link, seconds)
        link.handle(request())
        return [(m.time_boot_ms, m.roll) for m in of(run(link, 3.0 - seconds), "ATTITUDE")]

    early, late = attitudes_after_asking_at(0.46), attitudes_after_asking_at(1.02)
    assert all(t % 100 == 0 for t, _ in late)  # 10 Hz on the vehicle clock's tenths
    assert late == [a for a in early if a[0] >= late[0][0]]  # the same samples, whenever the ground station asked
    assert 19 <= len(late) <= 20


def test_a_message_for_another_system_is_ignored() -> None:
    link = make_link()
    link.handle(from_gcs(mavlink.MAVLink_command_long_message(7, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                                              0, 0, 0, 0, 0, 0, 0)))
    assert link.sim.armed
    assert link.ignored == 1


def test_arming_and_mode_commands_answer_like_a_vehicle() -> None:
    link = make_link(pilot=None)
    link.handle(command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0))
    link.handle(command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 19))
    msgs = run(link, 1.1)
    assert [(a.command, a.result) for a in of(msgs, "COMMAND_ACK")] == [
        (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_RESULT_ACCEPTED),
        (mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_RESULT_ACCEPTED),
    ]
    hb = of(msgs, "HEARTBEAT")[-1]
    assert hb.custom_mode == 19 and not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    link.handle(from_gcs(mavlink.MAVLink_set_mode_message(1, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0)))
    link.handle(command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1))
    link.handle(command(mavlink.MAV_CMD_DO_SET_MODE, 1, 3))  # AUTO: not flown by this vehicle model
    msgs = run(link, 1.1)
    assert [a.result for a in of(msgs, "COMMAND_ACK")] == [
        mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_FAILED]
    hb = of(msgs, "HEARTBEAT")[-1]
    assert hb.custom_mode == 0 and hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert any("mode change failed" in m.text for m in of(msgs, "STATUSTEXT"))


def manual(x: int = 0, y: int = 0, z: int = 500, r: int = 0) -> Any:
    return from_gcs(mavlink.MAVLink_manual_control_message(1, x, y, z, r, 0))


def test_manual_control_from_the_gcs_flies_and_others_are_ignored() -> None:
    link = make_link(pilot="hover")
    stranger = mavlink.MAVLink(None, srcSystem=42, srcComponent=1)
    link.handle(mavlink.MAVLink(None).parse_char(
        mavlink.MAVLink_manual_control_message(1, 1000, 0, 500, 0, 0).pack(stranger)))
    rc = of(run(link, 1.0), "RC_CHANNELS")[-1]
    assert rc.chan5_raw == 1500
    link.handle(manual(x=1000, r=-500, z=1000))
    rc = of(run(link, 1.0), "RC_CHANNELS")[-1]
    # JS_GAIN 0.5: full stick is 200 µs
    assert (rc.chan3_raw, rc.chan4_raw, rc.chan5_raw, rc.chan6_raw) == (1700, 1400, 1700, 1500)


def test_lost_manual_control_failsafe_disarms() -> None:
    link = make_link(pilot=None)
    link.handle(manual(x=500))
    msgs = run(link, 2.5)
    assert of(msgs, "HEARTBEAT")[-1].base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    msgs = run(link, 1.5)
    texts = [m.text for m in of(msgs, "STATUSTEXT")]
    assert "Lost manual control" in texts
    assert not link.sim.armed
    assert of(run(link, 1.1), "RC_CHANNELS")[-1].chan5_raw == 1500  # neutral sticks


def test_gcs_heartbeat_failsafe() -> None:
    link = make_link(pilot="hover")
    link.handle(from_gcs(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID,
                                                           0, 0, 0, 3)))
    run(link, 4.5)
    assert link.sim.armed
    msgs = run(link, 1.0)
    assert "GCS Failsafe" in [m.text for m in of(msgs, "STATUSTEXT")]
    assert not link.sim.armed


@pytest.mark.parametrize(("params", "frame_config"), [("bluerov2", 1.0), ("heavy_vonbenzon2022", 2.0)])
def test_frame_config_parameter(params: str, frame_config: float) -> None:
    link = make_link(params=params)
    link.handle(from_gcs(mavlink.MAVLink_param_request_read_message(1, 1, b"FRAME_CONFIG", -1)))
    msgs = run(link, 0.1)
    (value,) = of(msgs, "PARAM_VALUE")
    assert value.param_id == "FRAME_CONFIG" and value.param_value == frame_config


def test_messages_carry_the_simulated_measurements() -> None:
    link = make_link(pilot="descend", params="heavy_vonbenzon2022")
    parser = mavlink.MAVLink(None)
    checked = 0
    for _ in range(500):
        for msg in link.step():
            parsed = parser.parse_char(link.encode(msg))
            sample = link.last
            assert sample is not None
            if parsed.get_type() == "ATTITUDE":
                assert parsed.time_boot_ms == round(sample.t * 1000)
                assert parsed.roll == pytest.approx(sample.measured.roll, abs=1e-6)
                assert parsed.yaw == pytest.approx(sample.measured.yaw, abs=1e-6)
                checked += 1
            elif parsed.get_type() == "GLOBAL_POSITION_INT":
                assert parsed.relative_alt == round(-sample.measured.depth * 1000)
                checked += 1
            elif parsed.get_type() == "SERVO_OUTPUT_RAW":
                assert [parsed.servo1_raw, parsed.servo8_raw] == [round(sample.servo[0]), round(sample.servo[7])]
                checked += 1
    assert checked > 50


def test_ardusub_notices_a_magnetic_disturbance() -> None:
    link = VehicleLink(Simulation("bluerov2", pilot="hover", faults=["magnetic_interference:bias=30"], fault_at=1.0,
                                  seed=1))
    before = [m.text for m in of(run(link, 0.9), "STATUSTEXT")]
    after = [m for m in of(run(link, 1.0), "STATUSTEXT")]
    assert not any("mag anomaly" in text for text in before)
    assert [m.severity for m in after if "mag anomaly" in m.text] == [mavlink.MAV_SEVERITY_WARNING]


def test_a_thruster_fault_says_nothing() -> None:
    link = VehicleLink(Simulation("bluerov2", pilot="hover", faults=["thruster_failure:thruster=2"], fault_at=0.5,
                                  seed=1))
    texts = [m.text for m in of(run(link, 2.0), "STATUSTEXT")]
    assert texts == [link.autopilot.identity.firmware, "Frame: VECTORED"]


def test_heartbeat_base_mode_is_ardusubs() -> None:
    link = make_link(pilot=None)
    link.handle(command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0))
    link.handle(command(mavlink.MAV_CMD_DO_SET_MODE, 1, 19))
    assert of(run(link, 1.1), "HEARTBEAT")[-1].base_mode == 81  # MANUAL, disarmed, as a real log shows it
    link.handle(command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1))
    assert of(run(link, 1.1), "HEARTBEAT")[-1].base_mode == 209


def test_a_command_for_another_component_is_not_the_autopilots() -> None:
    link = make_link()
    camera = from_gcs(mavlink.MAVLink_command_long_message(1, 100, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                                           0, 0, 0, 0, 0, 0, 0))
    link.handle(camera)
    assert link.sim.armed and link.ignored == 1
    assert not of(run(link, 0.1), "COMMAND_ACK")


def test_autopilot_version_for_a_ground_station_that_asks() -> None:
    link = make_link()
    link.handle(command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION))
    msgs = run(link, 0.1)
    (version,) = of(msgs, "AUTOPILOT_VERSION")
    assert version.flight_sw_version >> 16 == (4 << 8) | 7
    assert version.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert [a.result for a in of(msgs, "COMMAND_ACK")] == [mavlink.MAV_RESULT_ACCEPTED]
