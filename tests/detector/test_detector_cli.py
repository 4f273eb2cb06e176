from pathlib import Path

from typer.testing import CliRunner

from aura.services.detector.cli import app
from aura.services.detector.model import default_model, default_model_path


def test_model_subcommand_shows_the_shipped_models() -> None:
    for frame in ("vectored", "vectored_6dof"):
        result = CliRunner().invoke(app, ["model", "--frame", frame])
        assert result.exit_code == 0, result.output
        m = default_model(frame)
        assert f"frame {frame}" in result.output
        assert f"seed {m.provenance.seed}" in result.output
        assert all(c in result.output for c in m.channels)
        assert m.regimes  # shipped models are calibrated per regime


def test_a_broken_model_file_is_refused_with_a_clear_message(tmp_path: Path) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "aura.normative/1", "channels": ["roll"]')
    result = CliRunner().invoke(app, ["model", str(bad)])
    assert result.exit_code == 2
    assert "not a usable normative model" in result.output
    serve = CliRunner().invoke(app, ["--model", str(bad)])
    assert serve.exit_code == 2
    assert "not a usable normative model" in serve.output
    wrong = CliRunner().invoke(app, ["--frame", "vectored_6dof", "--model", str(default_model_path("vectored"))])
    assert wrong.exit_code == 2 and "another set-up" in wrong.output
