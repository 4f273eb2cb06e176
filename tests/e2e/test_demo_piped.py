"""`aura demo --interactive` with the pilot's answers piped in: each line answers the question waiting, a conclusion
asks for nothing, and the second dive starts only once the first's case is stored."""

import subprocess
import sys
from pathlib import Path

import pytest


@pytest.mark.integration
@pytest.mark.slow
@pytest.mark.timeout(500)
def test_a_piped_script_answers_both_dives(tmp_path: Path) -> None:
    script = "caught_pulling\nconfirm tether_snag\nconfirm tether_snag\n"
    done = subprocess.run([sys.executable, "-m", "aura", "demo", "--interactive", "--gcs", "off", "--data-dir",
                           str(tmp_path / "demo")], input=script.encode(), capture_output=True, timeout=450,
                          cwd=tmp_path, check=False)
    out = done.stdout.decode()
    assert done.returncode == 0, out + done.stderr.decode()
    assert "Aborted" not in out
    stored = [i for i, line in enumerate(out.splitlines()) if line.startswith("memory stored case")]
    second = next(i for i, line in enumerate(out.splitlines()) if "second dive" in line)
    assert len(stored) == 2 and stored[0] < second < stored[1], out  # one dive at a time
    assert "you> caught_pulling" in out and "you> confirm tether_snag" in out
    lines = out.splitlines()
    conclusions = [i for i, line in enumerate(lines) if line.startswith("Agent B (conclusion)")]
    assert conclusions and all("you>" not in lines[i + 1] for i in conclusions if i + 1 < len(lines))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["demo"]  # nothing written where it was not told
