"""`aura telemetry`'s command line: bad settings give one clear line and exit code 2."""

from pathlib import Path

from typer.testing import CliRunner

from aura.services.telemetry.cli import app
from aura.services.telemetry.config import is_log, parse_replay_speed


def test_bad_replay_speed() -> None:
    result = CliRunner().invoke(app, ["--mavlink", "x.tlog", "--replay-speed", "fast"])
    assert result.exit_code == 2
    assert "replay speed must be a positive number or 'max'" in result.output


def test_missing_log(tmp_path: Path) -> None:
    result = CliRunner().invoke(app, ["--mavlink", str(tmp_path / "gone.tlog")])
    assert result.exit_code == 2
    assert "no such telemetry log" in result.output


def test_bad_config_file(tmp_path: Path) -> None:
    config = tmp_path / "aura.toml"
    config.write_text("[telemetry]\nrate = -1\n")
    result = CliRunner().invoke(app, ["--config", str(config)])
    assert result.exit_code == 2
    assert "[telemetry]" in result.output and "rate" in result.output


def test_helpers() -> None:
    assert parse_replay_speed("max") is None and parse_replay_speed("2.5") == 2.5
    assert is_log("/data/dive.tlog") and not is_log("udpin:0.0.0.0:14550") and not is_log("/dev/ttyACM0")


def test_info_summarises_a_log(tmp_path: Path) -> None:
    from aura.sim.config import SimSettings
    from aura.sim.run import build

    log = tmp_path / "dive.tlog"
    link = build(SimSettings(seed=1, frame="vectored_6dof")).link
    with log.open("wb") as out:
        for _ in range(250):  # 5 s
            for msg in link.step():
                out.write(round((1.7e9 + link.sim.t) * 1e6).to_bytes(8, "big") + link.encode(msg))
        out.write(b"\x00\x01\x02")  # a torn last record
    result = CliRunner().invoke(app, ["info", str(log)])
    assert result.exit_code == 0, result.output
    assert "vehicle system 1, frame vectored_6dof" in result.output
    assert "ALT_HOLD 100%" in result.output
    attitude = next(line for line in result.output.splitlines() if line.strip().startswith("ATTITUDE (1/1)"))
    assert 7.0 < float(attitude.split()[-2]) < 9.0  # ArduSub's default 8 Hz


def test_random_bytes_and_a_log_whose_stamps_jump_give_counts_and_a_true_span(tmp_path: Path) -> None:
    import random

    from aura.sim.config import SimSettings
    from aura.sim.run import build

    junk = tmp_path / "junk.tlog"
    junk.write_bytes(random.Random(5).randbytes(300_000))
    result = CliRunner().invoke(app, ["info", str(junk)])
    assert result.exit_code == 0 and result.exception is None, result.output
    assert "over 0.0 s of recording" in result.output and "corrupt" in result.output
    # 5 s of a vehicle, whose recorder's stamps leap a century ahead halfway, then back before 1970.
    log = tmp_path / "leap.tlog"
    link = build(SimSettings(seed=1)).link
    with log.open("wb") as out:
        for step in range(250):
            for msg in link.step():
                stamp = 1.7e9 + link.sim.t + (3.2e9 if step == 125 else 0.0)
                out.write(round(stamp * 1e6).to_bytes(8, "big") + link.encode(msg))
    result = CliRunner().invoke(app, ["info", str(log)])
    assert result.exit_code == 0, result.output
    span = float(result.output.split(" over ")[1].split(" s ")[0])
    assert 4.5 < span < 5.1  # a jump counts as no time
    assert "jumping 2 times" in result.output


def test_a_replay_at_real_speed_of_random_bytes_ends(tmp_path: Path) -> None:
    import random
    import threading

    from aura.common.config import BusConfig
    from aura.services.telemetry.config import TelemetrySettings
    from aura.services.telemetry.service import serve

    junk = tmp_path / "junk.tlog"
    junk.write_bytes(random.Random(1).randbytes(200_000))  # its stamps are years apart: paced, that never ends
    done = threading.Event()
    asm = serve(TelemetrySettings(mavlink=str(junk), replay_speed="1"), BusConfig(), done)
    assert asm.counts["samples"] == 0 and asm.counts["bad_data"] > 0
