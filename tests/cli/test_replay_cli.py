"""`aura replay`: bad arguments are refused before any service starts."""

from pathlib import Path

from typer.testing import CliRunner

from aura.app import app

runner = CliRunner()


def test_a_missing_log_is_refused(tmp_path: Path) -> None:
    result = runner.invoke(app, ["replay", str(tmp_path / "nowhere.tlog")])
    assert result.exit_code == 2
    assert "no such log file" in result.output


def test_an_unknown_parameter_set_is_refused(tmp_path: Path) -> None:
    log = tmp_path / "dive.tlog"
    log.write_bytes(b"")
    result = runner.invoke(app, ["replay", str(log), "--params", "no_such_vehicle"])
    assert result.exit_code == 2
    assert "no_such_vehicle" in result.output


def test_the_replayed_telemetry_says_at_least_what_it_replayed() -> None:
    from aura.replay import _at_least_info

    quiet = ["aura", "telemetry", "--log-level", "WARNING", "--mavlink", "dive.tlog"]
    assert _at_least_info(quiet) == ["aura", "telemetry", "--log-level", "INFO", "--mavlink", "dive.tlog"]
    chatty = ["aura", "telemetry", "--log-level", "DEBUG"]
    assert _at_least_info(chatty) == chatty  # a level asked lower stays


def test_a_log_of_random_bytes_empty_or_cut_short_ends_in_counts(tmp_path: Path) -> None:
    import random

    junk = tmp_path / "junk.tlog"
    junk.write_bytes(random.Random(11).randbytes(200_000))
    empty = tmp_path / "empty.tlog"
    empty.write_bytes(b"")
    cut = tmp_path / "cut.tlog"
    cut.write_bytes(random.Random(12).randbytes(9))
    for log in (junk, empty, cut):
        result = runner.invoke(app, ["replay", str(log)])
        assert result.exit_code == 2, result.output
        assert result.exception is None or isinstance(result.exception, SystemExit)
        assert "nothing to replay" in result.output and "corrupt" in result.output
        assert "Traceback" not in result.output

def test_the_twin_reads_the_configs_params_when_no_flag_is_given(tmp_path: Path) -> None:
    from aura.replay import edge_commands

    config = tmp_path / "aura.toml"
    config.write_text('[twin]\nparams = "heavy_vonbenzon2022"\n')
    log = tmp_path / "dive.tlog"
    commands = edge_commands(log, "max", params=None, vehicle=None, config=config)
    assert commands["twin"] == ("twin",)  # no --params default of its own over the config's
    assert commands["detector"] == ("detector", "--frame", "vectored_6dof")
    flagged = edge_commands(log, "max", params="bluerov2", vehicle=None, config=config)
    assert flagged["twin"] == ("twin", "--params", "bluerov2")
    assert flagged["detector"] == ("detector", "--frame", "vectored")


def test_an_unknown_vehicle_profile_is_refused(tmp_path: Path) -> None:
    log = tmp_path / "dive.tlog"
    log.write_bytes(b"")
    result = runner.invoke(app, ["replay", str(log), "--vehicle", str(tmp_path / "nobody")])
    assert result.exit_code == 2
    assert "no vehicle profile" in result.output
