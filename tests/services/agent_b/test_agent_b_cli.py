"""`aura agent-b` on the command line: the sessions listing and a bad setting, without a bus."""

from pathlib import Path

import pytest
from typer.testing import CliRunner

from aura.common.taxonomy import load_taxonomy
from aura.lab.fakes.examples import characterisation_for
from aura.services.agent_b.backend import RulesReasoner
from aura.services.agent_b.cli import app
from aura.services.agent_b.dialog import Dialogs
from aura.services.agent_b.store import FileStore


@pytest.fixture(autouse=True)
def no_config(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.delenv("AURA_CONFIG", raising=False)
    monkeypatch.chdir(tmp_path)  # no ./aura.toml of the developer's


def test_sessions_lists_what_the_state_directory_holds(tmp_path: Path) -> None:
    dialogs = Dialogs(load_taxonomy(), RulesReasoner(), lambda _t, _k: [], FileStore(tmp_path / "state"))
    sid = dialogs.on_characterisation(characterisation_for("buoyancy_loss", load_taxonomy())).turns[0].session
    result = CliRunner().invoke(app, ["sessions", "--state-dir", str(tmp_path / "state")], env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    assert sid in result.output and "open" in result.output


def test_a_bad_backend_is_a_clear_error() -> None:
    result = CliRunner().invoke(app, ["--llm", "gpt9"])
    assert result.exit_code == 2
    assert "agent_b" in result.output and "llm" in result.output


def test_a_state_directory_that_cannot_be_made_is_a_clear_error(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    result = CliRunner().invoke(app, ["--state-dir", str(blocker / "state")])
    assert result.exit_code == 2
    assert "state directory" in result.output
