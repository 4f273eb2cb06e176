"""`aura replay --no-dialog`: a recorded dive through the whole pipeline, unattended: a JSON report of what it found
when the log is over, and nothing written outside --data-dir."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

F1 = next((p for p in (Path(__file__).resolve().parents[3] / "shared/data/ardusub-sitl/F1.tlog",
                       Path("/work/shared/data/ardusub-sitl/F1.tlog")) if p.is_file()),
          Path("/work/shared/data/ardusub-sitl/F1.tlog"))


@pytest.mark.integration
@pytest.mark.slow
@pytest.mark.timeout(400)
@pytest.mark.skipif(not F1.is_file(), reason="the ArduPilot SITL recordings are not here")
def test_an_unattended_replay_reports_the_anomalies_and_exits_when_the_log_is_over(tmp_path: Path) -> None:
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    done = subprocess.run([sys.executable, "-m", "aura", "replay", str(F1), "--replay-speed", "max", "--no-dialog",
                           "--data-dir", str(tmp_path / "data")], stdin=subprocess.DEVNULL, capture_output=True,
                          timeout=380, cwd=cwd, check=False)
    assert done.returncode == 0, done.stderr.decode()[-3000:]
    report = json.loads(done.stdout)  # stdout is the report alone
    assert report["log"] == str(F1) and report["diagnoses"] == []
    assert report["anomalies"], "the detector raised nothing on the recording"
    for anomaly in report["anomalies"]:
        assert anomaly["characterised"] and anomaly["hypotheses"], anomaly
        assert abs(sum(anomaly["shares"].values()) - 1.0) < 1e-6
    assert list(cwd.iterdir()) == []  # nothing in the working directory
    assert {p.name for p in (tmp_path / "data").iterdir()} >= {"memory", "agent_b", "services.log", "aura.toml"}
    assert b"you>" not in done.stdout + done.stderr
