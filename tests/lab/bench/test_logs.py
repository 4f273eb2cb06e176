"""`aura bench logs`: sidecars, the figures over runs, and a real ArduSub SITL recording through the pipeline."""

import json
from collections.abc import Sequence
from pathlib import Path

import pytest

from aura.lab.bench.logs import (
    NOMINAL,
    EmptyTopside,
    Recording,
    RecordingError,
    Setup,
    default_folder,
    discover,
    measure_run,
    poisson_upper,
    read_sidecar,
    shipped,
    summarise,
)

DEV = default_folder()
needs_dev = pytest.mark.skipif(
    DEV is None, reason="the ArduSub SITL recordings (../shared/data/ardusub-sitl) are absent")


def test_hand_written_sidecar(tmp_path: Path) -> None:
    (tmp_path / "dive.tlog").write_bytes(b"")
    (tmp_path / "dive.toml").write_text('label = "buoyancy_loss"\nonset_s = 12.5\n')
    rec = read_sidecar(tmp_path / "dive.tlog")
    assert (rec.name, rec.label, rec.onset_s, rec.nominal) == ("dive", "buoyancy_loss", 12.5, False)
    (tmp_path / "calm.tlog").write_bytes(b"")
    (tmp_path / "calm.toml").write_text('label = "nominal"\nframe = "vectored"\n')
    assert read_sidecar(tmp_path / "calm.tlog").nominal
    assert [r.name for r in discover(tmp_path)] == ["calm", "dive"]


def test_bad_sidecars_say_why(tmp_path: Path) -> None:
    (tmp_path / "a.tlog").write_bytes(b"")
    with pytest.raises(RecordingError, match="no sidecar"):
        read_sidecar(tmp_path / "a.tlog")
    (tmp_path / "a.toml").write_text('label = "thruster_failure"\n')
    with pytest.raises(RecordingError, match="needs its onset"):
        read_sidecar(tmp_path / "a.tlog")
    (tmp_path / "a.toml").write_text("label = \n")
    with pytest.raises(RecordingError, match="unreadable"):
        read_sidecar(tmp_path / "a.tlog")
    with pytest.raises(RecordingError, match="no such folder"):
        discover(tmp_path / "missing")


def test_dev_meta_json_onset(tmp_path: Path) -> None:
    (tmp_path / "F9.tlog").write_bytes(b"")
    (tmp_path / "F9.meta.json").write_text(json.dumps({"label": "water_current", "frame": "vectored",
                                                       "event_times_rel_s": {"t0": 66.51}}))
    rec = read_sidecar(tmp_path / "F9.tlog")
    assert (rec.label, rec.onset_s, rec.frame) == ("water_current", 66.51, "vectored")


def test_summary_counts_nominal_hours_and_delays() -> None:
    runs = [
        {"run": "N", "label": NOMINAL, "nominal_s": 1800.0, "false_alarms": 1, "log_s": 1800.0, "replay_x": 30.0},
        {"run": "F", "label": "buoyancy_loss", "nominal_s": 1800.0, "false_alarms": 0, "log_s": 60.0,
         "replay_x": 20.0, "detected": True, "delay_s": 0.4, "agent_b_first": ("buoyancy_loss", 0.7),
         "agent_a": ("payload_shift", 0.5), "agent_b_after_check": ("buoyancy_loss", 0.95), "turns": 2,
         "max_wrong_probability": 0.3},
        {"run": "G", "label": "water_current", "nominal_s": 0.0, "false_alarms": 0, "log_s": 60.0, "replay_x": 20.0,
         "detected": False},
    ]
    s = summarise(runs)
    assert s["false_alarms_per_hour"] == 1.0
    assert s["false_alarms_per_hour_95_upper"] == pytest.approx(poisson_upper(1), abs=0.01)
    assert s["detected_share"] == 0.5 and s["median_delay_s"] == 0.4
    assert s["top1_share"] == 0.5 and s["top1_share_agent_a"] == 0.0
    assert s["nominal_runs_with_false_alarm"] == ["N"]
    assert s["real_time_factor"] == pytest.approx(1920.0 / 66.0, abs=0.1)


def test_poisson_upper_bound() -> None:
    assert poisson_upper(0) == pytest.approx(2.996, abs=1e-3)  # the rule of three
    assert poisson_upper(3) > 3.0


@needs_dev
def test_a_real_autopilot_thruster_fault_is_caught_after_its_onset_out_of_the_box() -> None:
    assert DEV is not None
    rec = read_sidecar(DEV / "F2.tlog")
    setup = shipped("vectored")
    assert setup.twin["input"] == "servo" and setup.detector["draw"] is False
    with EmptyTopside() as parts:
        out = measure_run(rec, setup, parts)
    assert out["detected"], out
    assert out["delay_s"] is not None and 0.0 <= out["delay_s"] <= 5.0
    assert out["false_alarms"] == 0
    assert out["log_s"] == pytest.approx(83.4, abs=1.0)
    assert out["agent_b_first"] is not None and out["turns"] is not None


@needs_dev
def test_a_recordings_fault_gives_the_anomaly_its_run_is_scored_on_and_a_nominal_one_none(tmp_path: Path) -> None:
    from aura.lab.bench.logs import caught_anomalies

    assert DEV is not None
    for name in ("F2", "N2"):
        for part in (f"{name}.tlog", f"{name}.meta.json"):
            (tmp_path / part).symlink_to(DEV / part)
    found = caught_anomalies(tmp_path)
    assert [label for label, _ in found] == ["thruster_degradation"]
    with EmptyTopside() as parts:
        scored = measure_run(read_sidecar(DEV / "F2.tlog"), shipped("vectored"), parts, agents=False)
    anomaly = found[0][1]
    assert scored["anomaly"] is not None and anomaly.test == scored["anomaly"]["test"]
    assert round(anomaly.md2, 1) == scored["anomaly"]["md2"]
    # commissioned on the folder's nominal recordings of the fault's frame: a second anomaly, from that setup
    asked: list[tuple[list[str], str]] = []

    def commissioner(pool: Sequence[Recording], name: str) -> Setup:
        asked.append(([r.name for r in pool], name))
        return shipped("vectored")

    both = caught_anomalies(tmp_path, commissioner)
    assert asked == [(["N2"], "N2")]
    assert [label for label, _ in both] == ["thruster_degradation"] * 2
