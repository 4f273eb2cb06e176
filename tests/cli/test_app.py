"""`aura`: every command listed without importing it, each listing line its command's own help."""

import subprocess
import sys

import pytest

from aura.app import COMMANDS, load


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_the_listing_says_what_the_command_says_of_itself(name: str) -> None:
    own = (load(name).help or "").split("\n\n")[0]
    assert COMMANDS[name].help == " ".join(own.split())


def test_aura_help_imports_no_command_module() -> None:
    code = ("import sys; from aura.app import main; sys.argv = ['aura', '--help']\n"
            "try:\n    main()\nexcept SystemExit:\n    pass\n"
            f"print(sorted(m for m in sys.modules if m in {sorted({e.module for e in COMMANDS.values()})!r}))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=60)
    assert out.stdout.strip().splitlines()[-1] == "[]"
    assert "calibrate-cases" in out.stdout
