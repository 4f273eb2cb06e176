"""Bad settings are refused with one line before any service starts, and every command that opens a Zenoh session
takes the same options, after its own name, with their defaults shown."""

import time
import tomllib
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from aura.app import app
from aura.common.config import ConfigError
from aura.settings import check_settings, merged_toml

runner = CliRunner()


def _refused(args: list[str], env: dict[str, str] | None = None) -> str:
    started = time.monotonic()
    result = runner.invoke(app, args, env=env)
    assert result.exit_code == 2, result.output
    assert time.monotonic() - started < 5.0  # nothing was started and waited on
    return result.output


def test_a_malformed_config_file_is_refused_by_the_demo_in_one_line(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[memory\ndata_dir = 3\n")
    out = _refused(["demo", "--data-dir", str(tmp_path / "demo")], env={"AURA_CONFIG": str(bad)})
    assert out.strip().count("\n") == 0 and "not valid TOML" in out and str(bad) in out
    assert not (tmp_path / "demo").exists()


def test_a_bad_value_or_an_unknown_section_is_refused_naming_it(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[telemetry]\nrate = -1\n")
    out = _refused(["demo", "--config", str(bad), "--data-dir", str(tmp_path / "demo")])
    assert "telemetry" in out and "rate" in out
    bad.write_text("[telemetri]\nrate = 1\n")
    with pytest.raises(ConfigError, match=r"unknown section\(s\) \[telemetri\]"):
        check_settings(bad)


def test_a_bad_llm_or_speed_is_refused_before_anything_starts(tmp_path: Path) -> None:
    assert _refused(["demo", "--llm", "nonsense", "--data-dir", str(tmp_path / "d")]).strip() == (
        "aura demo: --llm must be rules or ollama, not 'nonsense'")
    assert not (tmp_path / "d").exists()
    log = tmp_path / "dive.tlog"
    log.write_bytes(b"")
    out = _refused(["replay", str(log), "--replay-speed", "fast", "--data-dir", str(tmp_path / "r")])
    assert "replay speed must be a positive number or 'max', not 'fast'" in out
    assert not (tmp_path / "r").exists()
    assert "WARN" in _refused(["telemetry", "--log-level", "WARN"])


def test_a_missing_scenario_file_is_refused_naming_it(tmp_path: Path) -> None:
    missing = tmp_path / "paper-mine.toml"
    out = _refused(["bench", "paper", "--scenarios", str(missing)], env={"COLUMNS": "300"})
    assert "no scenario file at" in out and "paper-mine.toml" in out and "Traceback" not in out


def test_the_demo_keeps_the_users_settings_under_its_own_folders(tmp_path: Path) -> None:
    user = {"memory": {"data_dir": "/somewhere", "k": 5}, "agent_a": {"llm": {"model": "m"}}, "bus": {"root": "x"}}
    over = {"memory": {"data_dir": str(tmp_path)}, "agent_a": {"llm.backend": "rules"}}
    merged = tomllib.loads(merged_toml(user, over))
    assert merged == {"memory": {"data_dir": str(tmp_path), "k": 5},
                      "agent_a": {"llm": {"model": "m", "backend": "rules"}}, "bus": {"root": "x"}}


SESSION_COMMANDS = [["telemetry"], ["twin"], ["detector"], ["agent-a"], ["agent-b"], ["memory"], ["gcs-bridge"],
                    ["operator"], ["operator", "sessions"], ["operator", "show"], ["operator", "send"],
                    ["operator", "nominal"], ["up"], ["router"], ["replay"], ["demo"]]


@pytest.mark.parametrize("command", SESSION_COMMANDS, ids=" ".join)
def test_every_command_that_opens_a_session_takes_the_same_options_with_defaults(command: list[str]) -> None:
    result = runner.invoke(app, [*command, "--help"], env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    for option in ("--config", "--zenoh", "--connect", "--listen", "--log-level"):
        assert option in result.output, f"{' '.join(command)} lacks {option}"
    assert "[default: INFO]" in result.output
    assert "(./aura.toml if there)" in result.output
    assert "<bool>" not in result.output  # a flag takes no value, --help included


def test_the_session_options_go_after_the_subcommand_too() -> None:
    started = time.monotonic()
    result = runner.invoke(app, ["operator", "sessions", "--connect", "tcp/127.0.0.1:1"])
    assert result.exit_code == 1 and "nothing answers at tcp/127.0.0.1:1" in result.output
    assert time.monotonic() - started < 10.0


@pytest.mark.integration
def test_a_service_told_to_connect_where_nothing_answers_says_so_within_seconds(
    tmp_path: Path, aura: Any, free_port: Any, wait_for: Any,
) -> None:
    import socket

    log = tmp_path / "telemetry.log"
    with aura(["telemetry", "--connect", "tcp/127.0.0.1:1", "--mavlink",
               f"udpin:127.0.0.1:{free_port(socket.SOCK_DGRAM)}"], log=log):
        started = time.monotonic()
        wait_for(lambda: log.is_file() and "nothing answers at tcp/127.0.0.1:1" in log.read_text(),
                 "the warning", deadline=20.0)
        assert time.monotonic() - started < 20.0
