"""`aura bench demo`: which folder it clones, and how a failed step of the fresh set-up reads."""

import subprocess
from pathlib import Path

import pytest

from aura.lab.bench.demo import FreshRunError, checkout_root, fresh_setup


def _repo(path: Path, pyproject: str) -> Path:
    path.mkdir()
    (path / "pyproject.toml").write_text(pyproject)
    for argv in (["git", "init", "-q"], ["git", "add", "pyproject.toml"],
                 ["git", "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-q", "-m", "start"]):
        subprocess.run(argv, cwd=path, check=True)
    return path


def test_the_checkout_is_found_from_inside_it_and_only_for_this_project(tmp_path: Path) -> None:
    ours = _repo(tmp_path / "ours", '[project]\nname = "aura-rov"\n')
    (ours / "sub").mkdir()
    other = _repo(tmp_path / "other", '[project]\nname = "something-else"\n')
    plain = tmp_path / "plain"
    plain.mkdir()

    assert checkout_root(ours / "sub") == ours.resolve()
    assert checkout_root(other) is None
    assert checkout_root(plain) is None


@pytest.mark.slow
def test_an_install_that_fails_names_its_step_and_shows_pip(tmp_path: Path) -> None:
    broken = _repo(tmp_path / "broken", '[project]\nname = "aura-rov"\nversion = "not a version"\n')
    work = tmp_path / "work"
    work.mkdir()

    with pytest.raises(FreshRunError) as failed:
        fresh_setup(broken, work)

    message = str(failed.value)
    assert message.startswith("install: exit status")
    assert "project.version" in message  # the build's own complaint, kept for the reader
    assert (work / "aura" / "pyproject.toml").is_file()  # the clone was made before the install was tried
    assert not (work / "demo").exists()  # and the demo never ran
