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


def test_the_model_for_fitted_twins_is_shipped_and_tighter_where_the_damping_was_fitted() -> None:
    import numpy as np

    fleet, fitted = default_model("vectored"), default_model("vectored", commissioned=True)
    assert (fitted.channels, fitted.reanchor, fitted.twin_mode) == (fleet.channels, fleet.reanchor, fleet.twin_mode)
    assert "--commissioned" in fitted.provenance.command
    speeds = [fleet.channels.index(c) for c in ("vn", "ve")]
    held = "manoeuvre:1"
    ratio = np.sqrt(np.diag(fitted.regimes[held].covariance)) / np.sqrt(np.diag(fleet.regimes[held].covariance))
    assert (ratio[speeds] < 0.6).all()  # a fitted twin's speed at a held command is far closer
    shown = CliRunner().invoke(app, ["model", "--commissioned"])
    assert shown.exit_code == 0 and "seed 1" in shown.output
    assert "normative_vectored_commissioned.json" in shown.output
    missing = CliRunner().invoke(app, ["model", "--frame", "vectored_6dof", "--commissioned"])
    assert missing.exit_code == 2 and "aura calibrate --commissioned" in missing.output
