"""`aura commission`: the manoeuvres a log covers, the current sensor, the profile, and a real ArduSub SITL log."""

import math
from pathlib import Path

import pytest

from aura.commission import NEEDED_MIN, commission, coverage, current_sensor, manoeuvre, still_needed, write
from aura.common.profile import ProfileError, detector_settings, load_profile
from aura.common.schemas import Reading, Telemetry

DEV = next((p for p in (Path(__file__).resolve().parents[3] / "shared/data/ardusub-sitl",
                        Path("/work/shared/data/ardusub-sitl")) if p.is_dir()), None)


def _sample(t: float, *, armed: bool = True, yaw: float = 1500, forward: float = 1500, throttle: float = 1500,
            lateral: float = 1500, current: float | None = None, servo: float = 1500) -> Telemetry:
    values = {name: Reading(value=v, msg="RC_CHANNELS", field=name, unit="us") for name, v in (
        ("pilot_pitch", 1500), ("pilot_roll", 1500), ("pilot_throttle", throttle), ("pilot_yaw", yaw),
        ("pilot_forward", forward), ("pilot_lateral", lateral))}
    if current is not None:
        values["battery_current"] = Reading(value=current, msg="SYS_STATUS", field="current_battery", unit="A")
        values["battery_voltage"] = Reading(value=16.0, msg="SYS_STATUS", field="voltage_battery", unit="V")
        for i in range(1, 7):
            values[f"servo{i}"] = Reading(value=servo, msg="SERVO_OUTPUT_RAW", field=f"servo{i}_raw", unit="us")
    return Telemetry(vehicle="rov1", t=t, seq=1, armed=armed, mode="MANUAL", values=values)


def test_manoeuvres_by_stick() -> None:
    assert manoeuvre(_sample(0.0)) == "hover"
    assert manoeuvre(_sample(0.0, yaw=1560)) == "yaw turn"
    assert manoeuvre(_sample(0.0, forward=1420)) == "forward/reverse"
    assert manoeuvre(_sample(0.0, throttle=1400)) == "descent"
    assert manoeuvre(_sample(0.0, throttle=1600)) == "climb"
    assert manoeuvre(_sample(0.0, armed=False)) is None


def test_a_hover_only_commissioning_is_told_to_fly_turns() -> None:
    seen = coverage([(_sample(0.1 * i), None) for i in range(12600)])  # 21 minutes of hover
    assert seen == {"hover": pytest.approx(21.0, abs=0.01)}
    needs = still_needed(seen)
    assert any("yaw turn" in n for n in needs) and not any("hover" in n for n in needs)
    assert len(needs) == len(NEEDED_MIN) - 1
    # two minutes of hover made models that raised false alarms on development vehicles: not covered
    assert any("hover" in n for n in still_needed({"hover": 2.0}))


def test_the_current_sensor_is_learnt_only_where_the_draw_varies() -> None:
    from aura.common.thruster import draw

    pairs = []
    for i in range(400):
        pwm = 1500 + 300 * math.sin(i / 20.0)
        table = draw([pwm] * 6, 16.0)
        pairs.append((_sample(0.1 * i, current=4.0 + 2.5 * table, servo=pwm), None))
    learnt = current_sensor(pairs, "vectored")
    assert learnt is not None
    assert learnt.scale == pytest.approx(2.5, rel=0.02) and learnt.offset_a == pytest.approx(4.0, abs=0.1)
    idle = [(_sample(0.1 * i, current=1.0, servo=1500), None) for i in range(400)]
    assert current_sensor(idle, "vectored") is None


def test_a_missing_profile_says_how_to_make_one(tmp_path: Path) -> None:
    with pytest.raises(ProfileError, match="aura commission"):
        load_profile("rov9", tmp_path)


@pytest.mark.slow
@pytest.mark.skipif(DEV is None, reason="the ArduSub SITL recordings (../shared/data/ardusub-sitl) are absent")
def test_commissioning_a_real_autopilot_log_writes_a_profile_every_part_loads(tmp_path: Path) -> None:
    from aura.services.detector.model import load_model
    from aura.services.twin.config import TwinSettings

    assert DEV is not None
    made = commission([DEV / "N2.tlog"], "sitl", frame="vectored", fit_seconds=20.0, max_evaluations=4)
    write(made, tmp_path / "sitl")
    loaded = load_profile("sitl", tmp_path)
    assert loaded.profile.twin["input"] == "servo"
    model = load_model(loaded.model)
    assert model.twin_mode == "servo" and model.provenance.source == "logs"
    assert model.provenance.samples > 1000  # the log's own residuals, not a few among simulated ones
    TwinSettings(**loaded.twin_settings())  # the twin takes the profile's settings as they are
    fit = loaded.profile.fit
    assert set(fit.knobs) >= {"damping_surge", "buoyancy"}
    assert all(math.isfinite(k.std) for k in fit.knobs.values())
    assert fit.holdout_samples > 100 and fit.coverage_min
    # ArduSub SITL's current reads well above the T200 table: learnt, and handed to the detector
    assert loaded.profile.current is not None and loaded.profile.current.scale > 1.5
    assert detector_settings(loaded)["draw"] is True
    assert any(line.startswith("  seen:") for line in made.lines)
    assert fit.across_logs == {} and fit.across_logs_widened is None  # one log: none to hold out of the others
    # what the autocorrelated residuals were worth, said and kept: far fewer than the samples
    worth = fit.effective_samples["pooled"]
    assert set(worth) == set(model.channels)
    assert all(0 < n < model.provenance.samples / 3 for n in worth.values())
    assert any("worth" in line for line in made.lines)


def test_the_command_refuses_a_missing_log(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from aura.app import app

    result = CliRunner().invoke(app, ["commission", str(tmp_path / "none.tlog"), "--dir", str(tmp_path)])
    assert result.exit_code == 2
    assert "no such log file" in result.output
    empty = tmp_path / "empty.tlog"
    empty.write_bytes(b"")
    result = CliRunner().invoke(app, ["commission", str(empty), "--dir", str(tmp_path)])
    assert result.exit_code == 2
    assert "aura commission:" in result.output
    assert not (tmp_path / "rov1").exists()  # nothing half-written
