"""`aura sim`: the vehicle its settings describe, its command line, and real MAVLink 2 on a UDP socket."""

import socket
import threading
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from typer.testing import CliRunner

from aura.common.vehicle import load_params
from aura.sim.cli import app
from aura.sim.config import SimSettings, parse_speed
from aura.sim.run import build, serve


def test_a_randomised_vehicle_by_default_and_repeatable_by_seed() -> None:
    a, b = build(SimSettings(seed=4)), build(SimSettings(seed=4))
    other = build(SimSettings(seed=5))
    nominal = build(SimSettings(seed=4, nominal_vehicle=True))
    assert a.link.sim.params == b.link.sim.params
    assert a.link.sim.params != other.link.sim.params
    assert nominal.link.sim.params == load_params("bluerov2")
    assert a.link.sim.params.mass != nominal.link.sim.params.mass


def test_frame_and_params() -> None:
    assert build(SimSettings(frame="vectored_6dof", seed=1)).link.sim.params.n_thrusters == 8
    assert build(SimSettings(frame="vectored", seed=1)).link.sim.params.n_thrusters == 6
    assert build(SimSettings(params="heavy_wu2018", seed=1)).link.frame == "vectored_6dof"
    with pytest.raises(ValueError, match="not --frame vectored"):
        build(SimSettings(params="heavy_wu2018", frame="vectored"))


def test_faults_are_parsed_with_their_onset() -> None:
    built = build(SimSettings(seed=1, faults=["thruster_degradation:thruster=2,efficiency=0.3", "water_current"],
                              fault_at=12.0))
    faults = built.link.sim.faults.faults
    assert [(f.name, f.onset) for f in faults] == [("thruster_degradation", 12.0), ("water_current", 12.0)]
    assert faults[0].params["efficiency"] == 0.3
    with pytest.raises(ValueError, match="unknown fault"):
        build(SimSettings(faults=["gremlins"]))


def test_speed() -> None:
    assert parse_speed("max") is None
    assert parse_speed("20") == 20.0
    for bad in ("0", "-1", "fast", "inf", "nan"):
        with pytest.raises(ValueError, match="speed"):
            parse_speed(bad)


def test_serve_sends_ardusub_mavlink2_on_udp() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as gcs:
        gcs.bind(("127.0.0.1", 0))
        gcs.settimeout(5.0)
        port = gcs.getsockname()[1]
        settings = SimSettings(mavlink=f"udpout:127.0.0.1:{port}", seed=2, duration=3.0, speed="max",
                               profile="hover")
        stats = serve(settings, threading.Event())
        parser = mavlink.MAVLink(None)
        kinds = set()
        gcs.setblocking(False)
        while True:
            try:
                packet = gcs.recv(4096)
            except BlockingIOError:
                break
            assert packet[0] == 0xFD
            msg = parser.parse_char(packet)
            assert (msg.get_srcSystem(), msg.get_srcComponent()) == (1, 1)
            kinds.add(msg.get_type())
    assert stats.vehicle_time == pytest.approx(3.0)
    assert stats.sent > 100
    assert {"HEARTBEAT", "ATTITUDE", "VFR_HUD", "GLOBAL_POSITION_INT", "SERVO_OUTPUT_RAW", "RC_CHANNELS",
            "SCALED_PRESSURE2", "SYS_STATUS", "STATUSTEXT"} <= kinds


def test_serve_answers_a_ground_station_on_the_same_socket() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as gcs:
        gcs.bind(("127.0.0.1", 0))
        port = gcs.getsockname()[1]
        stop = threading.Event()
        settings = SimSettings(mavlink=f"udpout:127.0.0.1:{port}", seed=2, speed="1", profile="none")
        runner = threading.Thread(target=serve, args=(settings, stop))
        runner.start()
        try:
            gcs.settimeout(5.0)
            _, sim_addr = gcs.recvfrom(4096)
            mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
            gcs.sendto(mavlink.MAVLink_command_long_message(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, 1, 19, 0, 0, 0, 0, 0)
                       .pack(mav), sim_addr)
            parser = mavlink.MAVLink(None)
            ack = None
            for _ in range(500):
                msg = parser.parse_char(gcs.recv(4096))
                if msg.get_type() == "COMMAND_ACK":
                    ack = msg
                    break
        finally:
            stop.set()
            runner.join(timeout=10)
    assert ack is not None
    assert (ack.command, ack.result, ack.target_system) == (mavlink.MAV_CMD_DO_SET_MODE, 0, 255)


def test_cli_rejects_bad_settings_with_a_clear_line() -> None:
    runner = CliRunner()
    result = runner.invoke(app, ["--fault", "gremlins"])
    assert result.exit_code == 2
    assert "unknown fault 'gremlins'" in result.output
    result = runner.invoke(app, ["--speed", "fast"])
    assert result.exit_code == 2 and "speed must be" in result.output
    result = runner.invoke(app, ["--frame", "quad"])
    assert result.exit_code == 2 and "frame" in result.output


def test_cli_lists_faults_and_profiles() -> None:
    runner = CliRunner()
    result = runner.invoke(app, ["faults"])
    assert result.exit_code == 0 and "thruster_failure:thruster=<required>" in result.output
    assert "ballast_lost:mass=0.5  (not in the taxonomy" in result.output
    result = runner.invoke(app, ["profiles"])
    assert result.exit_code == 0 and "mission" in result.output.split()


def test_a_vehicle_for_a_ground_station_boots_disarmed() -> None:
    assert not build(SimSettings(seed=1, profile="none")).link.sim.armed
    assert build(SimSettings(seed=1, profile="hover")).link.sim.armed


def test_serve_records_a_tlog_that_replays_on_vehicle_time(tmp_path: Path) -> None:
    from aura.services.telemetry.assembler import Assembler
    from aura.services.telemetry.config import TelemetrySettings
    from aura.services.telemetry.service import open_link

    log = tmp_path / "sim.tlog"
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sink:
        sink.bind(("127.0.0.1", 0))
        settings = SimSettings(mavlink=f"udpout:127.0.0.1:{sink.getsockname()[1]}", seed=2, duration=6.0,
                               speed="max", profile="descend", tlog=str(log))
        stats = serve(settings, threading.Event())
    reader = open_link(TelemetrySettings(mavlink=str(log)))
    asm = Assembler()
    stamps, samples = [], []
    try:
        while (msg := reader.recv_match()) is not None:
            assert msg.get_type() != "BAD_DATA"
            stamps.append(msg._timestamp)
            asm.feed(msg, msg._timestamp)
            samples += asm.samples()
    finally:
        reader.close()
    assert len(stamps) == stats.sent
    # Stamped on vehicle time, so the log spans the flight, not the fraction of a second it took.
    assert stamps[-1] - stamps[0] == pytest.approx(6.0, abs=0.15)
    assert len(samples) >= 55 and all(s is not None and s.mode == "ALT_HOLD" for s in samples)
