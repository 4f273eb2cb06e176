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
