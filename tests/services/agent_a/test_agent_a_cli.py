"""`aura agent-a characterise`: one anomaly from a file, through the sub-app's own typer runner."""

import json
from pathlib import Path

from typer.testing import CliRunner

from aura.common.schemas import encode, to_builtins
from aura.lab.fakes.ollama_server import OllamaServer
from aura.lab.fakes.samples import DEG, build
from aura.services.agent_a.cli import app

HEADING = [("heading", 2 * DEG, 35 * DEG, 0.8), ("yaw_rate", 0.0, 0.01, 0.01)]
runner = CliRunner()


def test_characterise_a_json_file_with_cases(tmp_path: Path) -> None:
    anomaly = tmp_path / "anomaly.json"
    anomaly.write_text(json.dumps(to_builtins(build(HEADING))))
    cases = tmp_path / "cases.json"
    cases.write_text(json.dumps([{"case_id": "case-1", "label": "magnetic_interference", "score": 0.9}]))
    result = runner.invoke(app, ["characterise", str(anomaly), "--cases", str(cases), "--json"])
    assert result.exit_code == 0, result.output
    out = json.loads(result.stdout)
    assert out["schema"] == "aura.characterisation/1"
    assert out["suspected"]["label"] == "magnetic_interference"
    assert out["backend"] == "rules (deterministic)"


def test_characterise_msgpack_through_the_fake_ollama(tmp_path: Path) -> None:
    anomaly = tmp_path / "anomaly.msgpack"
    anomaly.write_bytes(encode(build(HEADING)))
    answer = json.dumps({"text": "Heading is off by 33 degrees."})
    with OllamaServer([answer]) as server:
        result = runner.invoke(app, ["characterise", str(anomaly), "--llm", "ollama", "--ollama-host", server.host])
    assert result.exit_code == 0, result.output
    assert "Heading is off by 33 degrees." in result.stdout
    assert "backend: ollama (gemma3:4b)" in result.stdout


def test_bad_input_is_one_clear_line(tmp_path: Path) -> None:
    broken = tmp_path / "broken.json"
    broken.write_text('{"schema": "aura.anomaly/1", "id": ')
    result = runner.invoke(app, ["characterise", str(broken)])
    assert result.exit_code == 2 and "agent-a:" in result.output
    unknown = runner.invoke(app, ["characterise", str(broken), "--llm", "gpt"])
    assert unknown.exit_code == 2 and "agent_a.llm" in unknown.output
    missing = runner.invoke(app, ["characterise", str(tmp_path / "nope.json")])
    assert missing.exit_code == 2
