"""The in-process pipeline (sim MAVLink → Assembler → twin), calibration from runs and from a .tlog."""

from pathlib import Path

import msgspec
import numpy as np
import pytest
from typer.testing import CliRunner

from aura.calibrate import BENCH_SEED_BASE, build_model, calibrate, calibration_scenarios
from aura.pipeline import Scenario, pairs, replay, twin_setup
from aura.services.detector.model import load_model
from aura.services.detector.residuals import default_channels


def test_pairs_share_t_and_know_their_source() -> None:
    got = list(pairs(Scenario(pilot="yaw", seed=5, duration=3.0)))
    assert 25 <= len(got) <= 31  # 10 Hz
    for real, twin in got:
        assert real.t == twin.t
        assert real.source == "real" and twin.source == "twin"
    real, twin = got[-1]
    assert real.values["servo1"].msg == "SERVO_OUTPUT_RAW"
    assert "servo1" in twin.values and "yaw_rate" in twin.values
    assert Scenario(faults=("buoyancy_loss:mass=0.3",), fault_at=12.0).onset == 12.0
    assert Scenario().onset is None


def test_a_vehicle_seed_keeps_the_vehicle_and_changes_the_run() -> None:
    from aura.pipeline import _simulation

    first = _simulation(Scenario(seed=7, vehicle_seed=42))
    again = _simulation(Scenario(seed=8, vehicle_seed=42))
    other = _simulation(Scenario(seed=8))
    assert first.params == again.params
    assert first.params != other.params
    a = [r.values["depth"].value for r, _ in pairs(Scenario(pilot="descend", seed=7, vehicle_seed=42, duration=4.0))]
    b = [r.values["depth"].value for r, _ in pairs(Scenario(pilot="descend", seed=8, vehicle_seed=42, duration=4.0))]
    assert a != b  # the same vehicle, another run (its sensor noise)


def test_twin_setup_names_what_a_model_is_made_for() -> None:
    frame, mode, policy = twin_setup(Scenario())
    assert (frame, mode) == ("vectored", "pilot")
    assert "period=" in policy
    assert twin_setup(Scenario(twin={"reanchor_period": 5.0}))[2] != policy


def test_calibration_seeds_stay_clear_of_the_benchmark() -> None:
    runs = calibration_scenarios(5, 10, params="bluerov2", duration=10.0)
    assert [r.seed for r in runs] == [10, 11, 12, 13, 14]
    assert len({r.pilot for r in runs}) == 5
    with pytest.raises(ValueError, match="benchmark"):
        calibration_scenarios(5, BENCH_SEED_BASE - 2, params="bluerov2", duration=10.0)


def test_calibration_is_repeatable_from_its_seed() -> None:
    a = build_model(runs=2, seed=3, duration=12.0, jobs=1)
    b = build_model(runs=2, seed=3, duration=12.0, jobs=1)
    c = build_model(runs=2, seed=4, duration=12.0, jobs=1)
    assert a.channels == list(default_channels("vectored"))
    assert a.mean == b.mean and a.covariance == b.covariance
    assert a.mean != c.mean
    assert a.provenance.seed == 3 and a.provenance.runs == 2 and a.provenance.samples > 100
    assert a.heading == "rate_corrected"
    np.linalg.cholesky(a.sigma)


@pytest.mark.slow
def test_a_commissioned_calibration_fits_each_runs_twin_first() -> None:
    plain = build_model(runs=1, seed=3, duration=20.0, jobs=1)
    fitted = build_model(runs=1, seed=3, duration=20.0, jobs=1, commission_s=10.0)
    assert "--commissioned" in fitted.provenance.command and "--commissioned" not in plain.provenance.command
    assert "fitted to 10 s per profile" in fitted.provenance.vehicles
    assert fitted.provenance.samples == plain.provenance.samples  # the same run, against another twin
    assert fitted.mean != plain.mean


def test_calibrate_command_writes_a_model(tmp_path: Path) -> None:
    import typer

    app = typer.Typer()
    app.command()(calibrate)
    out = tmp_path / "m.json"
    result = CliRunner().invoke(app, ["--runs", "1", "--duration", "12", "--jobs", "1", "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "wrote" in result.output
    model = load_model(out)
    assert model.frame == "vectored" and model.provenance.source == "simulation"
    missing = CliRunner().invoke(app, ["--from-log", str(tmp_path / "absent.tlog"), "--out", str(out)])
    assert missing.exit_code != 0


def _write_tlog(path: Path, seconds: float) -> None:
    """A .tlog as a ground station records it: 8-byte big-endian µs timestamps before each message."""
    import msgspec

    from aura.services.telemetry.config import TelemetrySettings
    from aura.services.telemetry.joining import stream_requests
    from aura.sim.run import record
    from aura.sim.simulation import Simulation
    from aura.sim.vehicle_link import VehicleLink

    sim = Simulation("bluerov2", pilot="mission", seed=9)
    link = VehicleLink(sim)
    for request in stream_requests(msgspec.convert({}, TelemetrySettings), link.system_id, link.component_id):
        link.handle(request)
    record(link, path, seconds, epoch=1.7e9)


def test_calibration_from_a_log_and_refining_a_model(tmp_path: Path) -> None:
    log = tmp_path / "dive.tlog"
    _write_tlog(log, 15.0)
    got = list(replay(str(log)))
    assert len(got) > 100
    assert all(r.t == w.t for r, w in got)
    import typer

    app = typer.Typer()
    app.command()(calibrate)
    out = tmp_path / "logs.json"
    result = CliRunner().invoke(app, ["--from-log", str(log), "--out", str(out)])
    assert result.exit_code == 0, result.output
    from_logs = load_model(out)
    assert from_logs.provenance.source == "logs" and from_logs.provenance.logs == [str(log)]
    base = tmp_path / "base.json"
    older = msgspec.structs.replace(build_model(runs=1, seed=2, duration=12.0, jobs=1), heading="integrated")
    older.save(base)
    refined = tmp_path / "refined.json"
    result = CliRunner().invoke(app, ["--from-log", str(log), "--refine", str(base), "--out", str(refined)])
    assert result.exit_code == 0, result.output
    r = load_model(refined)
    assert r.provenance.source == "simulation+logs"
    assert r.heading == "integrated"  # the logs' residuals were built as the refined model's were
    assert r.provenance.samples == load_model(base).provenance.samples + from_logs.provenance.samples
    # a truncated log is survived: what was read counts, the rest is dropped
    cut = tmp_path / "cut.tlog"
    cut.write_bytes(log.read_bytes()[: log.stat().st_size // 2 + 7])
    assert len(list(replay(str(cut)))) > 10
