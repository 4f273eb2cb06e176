"""`aura memory list|show|export|import|forget|reindex` and `aura knowledge index` through typer's runner."""

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from aura.services.memory.cli import app, knowledge_app
from aura.services.memory.config import MemorySettings
from aura.services.memory.core import Memory

runner = CliRunner()


@pytest.fixture
def filled(settings: MemorySettings, make_diagnosis) -> MemorySettings:
    memory = Memory(settings)
    assert memory.open()
    for i, label in enumerate(("tether_snag", "payload_shift", "water_current")):
        assert memory.on_diagnosis(make_diagnosis(label, f"s{i}", seed=i)).stored
    assert memory.on_diagnosis(make_diagnosis("battery_sag", "s-new", new=True, description="battery sagged",
                                              pattern="thruster_degradation")).stored
    memory.close()
    return settings


def invoke(*args: str) -> tuple[int, str, str]:
    result = runner.invoke(app, list(args))
    return result.exit_code, result.stdout, result.stderr


def test_export_import_export_is_exact(filled: MemorySettings, tmp_path: Path) -> None:
    first = tmp_path / "cases.jsonl"
    code, _, err = invoke("export", str(first), "--data-dir", filled.data_dir)
    assert code == 0, err
    lines = first.read_text().splitlines()
    assert len(lines) == 4
    assert all(set(json.loads(line)) == {"id", "payload"} for line in lines)
    other = tmp_path / "other"
    code, out, err = invoke("import", str(first), "--data-dir", str(other))
    assert code == 0, err
    assert "imported 4 cases" in out
    code, again, _ = invoke("export", "--data-dir", str(other))
    assert code == 0
    assert again == first.read_text()
    code, labels_out, _ = invoke("labels", "--data-dir", str(other))
    assert "battery_sag" in labels_out  # a learned label travels with its cases


def test_import_reports_bad_lines_and_keeps_the_good_ones(filled: MemorySettings, tmp_path: Path) -> None:
    good = tmp_path / "cases.jsonl"
    invoke("export", str(good), "--data-dir", filled.data_dir)
    mixed = tmp_path / "mixed.jsonl"
    mixed.write_text(good.read_text().splitlines()[0] + "\n{not json\n" + json.dumps({"id": "x", "payload": {}}) + "\n")
    target = tmp_path / "target"
    code, out, err = invoke("import", str(mixed), "--data-dir", str(target))
    assert code == 1
    assert "mixed.jsonl:2:" in err and "mixed.jsonl:3:" in err
    assert "imported 1 cases" in out


def test_list_show_and_forget(filled: MemorySettings) -> None:
    code, out, _ = invoke("list", "--json", "--data-dir", filled.data_dir)
    assert code == 0
    rows = [json.loads(line) for line in out.splitlines()]
    assert {r["label"] for r in rows} == {"tether_snag", "payload_shift", "water_current", "battery_sag"}
    code, out, _ = invoke("list", "--json", "--label", "payload_shift", "--data-dir", filled.data_dir)
    assert [json.loads(line)["session"] for line in out.splitlines()] == ["s1"]
    code, out, _ = invoke("show", "s0", "--data-dir", filled.data_dir)
    assert code == 0
    shown = json.loads(out)
    assert shown["label"] == "tether_snag" and shown["archive_file"].endswith("s0.json")
    code, out, _ = invoke("forget", shown["case_id"], "--yes", "--data-dir", filled.data_dir)
    assert code == 0 and "forgot 1" in out
    code, _, err = invoke("show", "s0", "--data-dir", filled.data_dir)
    assert code == 1 and "no case" in err
    assert Path(shown["archive_file"]).exists()  # the session archive stays


def test_reindex_moves_the_store_to_another_embedding(filled: MemorySettings) -> None:
    from aura.lab.fakes.ollama_server import OllamaServer

    with OllamaServer(embed_dim=24) as server:
        env = {"AURA_MEMORY__OLLAMA_HOST": server.host}
        result = runner.invoke(app, ["list", "--embedding", "ollama", "--data-dir", filled.data_dir], env=env)
        assert result.exit_code == 2 and "aura memory reindex" in result.stderr
        result = runner.invoke(app, ["reindex", "--embedding", "ollama", "--data-dir", filled.data_dir], env=env)
        assert result.exit_code == 0, result.stderr
        result = runner.invoke(app, ["list", "--json", "--embedding", "ollama", "--data-dir", filled.data_dir], env=env)
        assert result.exit_code == 0
        assert len(result.stdout.splitlines()) == 4
    assert not (Path(filled.data_dir) / "reindex-backup.jsonl").exists()


def test_a_locked_store_makes_management_commands_say_so(filled: MemorySettings) -> None:
    holder = Memory(filled)
    assert holder.open()
    code, _, err = invoke("list", "--data-dir", filled.data_dir)
    holder.close()
    assert code == 1 and "held by another process" in err


def test_knowledge_index_and_search(settings: MemorySettings, tmp_path: Path) -> None:
    docs = tmp_path / "docs"
    docs.mkdir()
    note = "# Winch\n\n## Brake\n\nThe winch brake slips when wet.\n\n## Sources\n\n- Winch manual\n"
    (docs / "winch.md").write_text(note)
    result = runner.invoke(knowledge_app, ["index", str(docs), "--data-dir", settings.data_dir])
    assert result.exit_code == 0, result.stderr
    assert "indexed 1 files as 1 chunks" in result.stdout
    result = runner.invoke(knowledge_app, ["search", "winch brake", "--data-dir", settings.data_dir])
    assert result.exit_code == 0
    assert "docs/winch.md" in result.stdout and "Winch manual" in result.stdout
    result = runner.invoke(knowledge_app, ["index", str(tmp_path / "nope"), "--data-dir", settings.data_dir])
    assert result.exit_code == 1 and "does not exist" in result.stderr
