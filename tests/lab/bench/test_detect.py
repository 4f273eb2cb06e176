"""`aura bench detect` in its quick form: every figure the issue names is there and well-formed."""

from pathlib import Path

import pytest

from aura.calibrate import BENCH_SEED_BASE
from aura.common.taxonomy import load_taxonomy
from aura.lab.bench.detect import DETECTORS, SWEEP, cases, fault_spec
from aura.sim.faults import parse_fault
from aura.sim.pilot import PROFILES


def given(figure: float | None) -> float:
    """A figure the quick bench measures (None: nothing to measure it on, a failure here)."""
    assert figure is not None
    return figure


def test_cases_cover_the_taxonomy_on_seeds_clear_of_calibration() -> None:
    import numpy as np

    faults, nominal, tuning = cases(quick=False, seed=1)
    labels = {c.label for c in faults}
    assert labels == set(load_taxonomy().labels)
    assert {c.pilot for c in faults} == {"hover", "descend", "yaw", "transit", "mission"}
    assert sum(c.duration for c in nominal) >= 30 * 3600
    seeds = [c.seed for c in [*faults, *nominal, *tuning]]
    assert min(seeds) >= BENCH_SEED_BASE and len(set(seeds)) == len(seeds)
    for c in faults:
        assert c.onset < c.duration
        parse_fault(c.spec, c.onset, 6)  # every spec is one the simulator takes
    rng = np.random.default_rng(0)
    for label in labels:
        assert parse_fault(fault_spec(label, 1.0, rng, 6)).name == label


@pytest.mark.slow
def test_quick_bench_reports_every_figure() -> None:
    from aura.lab.bench.detect import run

    result = run(True, 1)
    assert result["nominal_hours"] > 0
    assert result["samples_per_s"] > 0
    for name in DETECTORS:
        figures = result[name]
        assert 0.0 <= given(figures["detection_rate"]) <= 1.0
        assert set(figures["median_delay_s"]) == set(load_taxonomy().labels)
        assert given(figures["false_alarms_per_hour"]) >= 0.0
        assert given(figures["false_alarms_per_hour_95_upper"]) > given(figures["false_alarms_per_hour"])
        assert all(0.0 <= v <= 1.0 for curve in figures["detection_rate_vs_magnitude"].values()
                   for v in curve.values())
    assert result["detection_rate"] == result["chi2"]["detection_rate"]
    # the hold test watched some of the nominal running, and its measured spread is of the order it assumes
    hold = result["hold"]
    assert 0.0 < given(hold["watched_share"]) < 1.0
    assert 0.3 * hold["sigma"] < given(hold["nominal_sigma"]) < 2.0 * hold["sigma"]
    assert all(0.0 <= given(v) <= 1.0 for v in hold["raised_share_by_label"].values())


@pytest.mark.slow
def test_commissioning_makes_each_pool_vehicle_a_profile_from_its_own_logs(tmp_path: Path) -> None:
    from aura.common.profile import load_profile
    from aura.common.vehicle import load_params
    from aura.lab.bench.commissioning import profile_model
    from aura.lab.bench.detect import commissioned_pool

    faults, nominal, tuning = cases(quick=True, seed=1)
    faults2, nominal2, tuning2, summary = commissioned_pool(faults, nominal, tuning, quick=True, seed=1,
                                                     folder=str(tmp_path), workers=1)
    assert summary["vehicles"] == 1 and summary["widened_median"] >= 1.0
    assert "buoyancy" in summary["knobs"]
    vehicles = {c.vehicle_seed for c in [*faults2, *nominal2, *tuning2]}
    assert len(vehicles) == 1 and None not in vehicles
    assert [c.seed for c in faults2] == [c.seed for c in faults]  # the same runs, on the pool's vehicle
    profile = load_profile(faults2[0].profile or "")
    assert load_params(profile.twin_params) != load_params("bluerov2")
    # The profile as `aura commission` writes it: the twin on the outputs, flying its own attitude (commissioning
    # measured it), the model from the logs' residuals.
    scenario = faults2[0].scenario()
    assert scenario.twin == {"input": "servo", "params": profile.twin_params, "follow": []}
    assert scenario.vehicle_seed == faults2[0].vehicle_seed
    model = profile_model(profile.folder)
    assert model.provenance.source == "logs" and model.twin_mode == "servo"
    # Every pilot profile's dive and the strafing one `aura commission` asks for.
    assert [Path(p).stem for p in model.provenance.logs] == [*PROFILES, "strafe"]
    assert "--commissioned" in model.provenance.command


def test_the_oracle_sees_what_the_telemetry_shows_and_not_what_it_cannot() -> None:
    from aura.lab.bench.detect import DetectRun, oracle_view
    from aura.pipeline import real_samples
    from aura.services.detector.model import default_model

    channels = default_model("vectored").channels

    def seen(spec: str, pilot: str, onset: float = 5.0) -> tuple[float | None, bool]:
        case = DetectRun(spec.partition(":")[0], spec, 1.0, pilot, 4242, onset, False, onset + 10.0)
        faulty = {r.t: r for r in real_samples(case.scenario()) if r.t >= case.onset}
        return oracle_view(case, faulty, channels)

    listing, traced = seen("payload_shift:roll=10", "hover")
    assert listing is not None and listing < 1.0 and traced
    # A dead horizontal thruster changes nothing once the vehicle hovers settled: not a bit of a channel moves.
    assert seen("thruster_failure:thruster=1", "hover", onset=20.0) == (None, False)
    # Until the fault the two runs are the same run: the same vehicle, the same sensor noise.
    clean = list(real_samples(DetectRun("nominal", "", 0.0, "hover", 4242, 6.0, False, 8.0).scenario()))
    faulty = list(real_samples(DetectRun("payload_shift", "payload_shift:roll=10", 1.0, "hover", 4242, 6.0, False,
                                    8.0).scenario()))
    assert [r.t for r in clean] == [r.t for r in faulty]
    assert all(a.values == b.values for a, b in zip(clean, faulty, strict=True) if a.t < 6.0)
    assert any(a.values["roll"] != b.values["roll"] for a, b in zip(clean, faulty, strict=True) if a.t > 7.0)


def test_only_the_benches_that_fly_vehicles_take_commissioned() -> None:
    import typer

    from aura.lab.bench.cli import COMMISSIONED, measure

    assert set(COMMISSIONED) == {"detect", "paper"}
    with pytest.raises(typer.BadParameter, match="detect and paper"):
        measure("memory", True, 1, commissioned=True)


@pytest.mark.slow
def test_the_quick_commissioned_bench_scores_each_vehicle_profile_beside_the_shipped_twin() -> None:
    from aura.lab.bench.detect import run

    result = run(True, 1, commissioned=True)
    assert result["commissioning"]["vehicles"] == 1
    assert 0.0 <= given(result["detection_rate"]) <= 1.0
    assert 0.0 < given(result["oracle"]["observable_share"]) <= 1.0
    assert given(result["detection_rate_observable"]) >= given(result["detection_rate"])
    assert given(result["false_alarms_per_hour_95_upper"]) > given(result["false_alarms_per_hour"])
    shipped = result["chi2_shipped"]
    assert 0.0 <= given(shipped["detection_rate_observable"]) <= 1.0
    assert given(shipped["false_alarms_per_hour_95_upper"]) > 0.0
    # Every fault case is at the taxonomy's smallest magnitude; the bounds count the oracle's faults missed.
    assert set(result["chi2"]["detection_rate_vs_magnitude"]["water_current"]) == {"1x"}
    bounds = result["bounds"]
    seen = sum(bounds["observable"].values())
    assert seen > 0 and all(bounds["missed_observable"].get(k, 0) <= n for k, n in bounds["observable"].items())
    missed = sum(bounds["missed_observable"].values())
    assert round(1.0 - missed / seen, 3) == result["detection_rate_observable"]
    assert sum(bounds["false_alarms_by_profile"].values()) == result["chi2"]["false_alarms"]
    # The configured detector among the swept ones, most sensitive first, each scored on the same runs.
    configured = result["settings"]["false_alarm_probability"]
    points = result["trade_off"]
    assert [p["false_alarm_probability"] for p in points] == sorted([configured, *SWEEP], reverse=True)
    mine = next(p for p in points if p["false_alarm_probability"] == configured)
    assert (mine["false_alarms"], mine["detection_rate_observable"]) == (
        result["chi2"]["false_alarms"], result["detection_rate_observable"])
    assert all(0.0 <= given(p["detection_rate_observable"]) <= 1.0 for p in points)


def test_an_adaptation_dive_leaves_an_adapted_detector_with_nominal_running_off() -> None:
    import numpy as np

    from aura.lab.bench.detect import _adapt_job, _detector
    from aura.services.detector.model import default_model

    model = default_model("vectored")
    vehicle, state, _marked = _adapt_job((4242, None, 4300, model, 20.0))
    assert vehicle == 4242
    assert state.updates > 100 and not state.nominal and state.events == []
    # it learnt this vehicle's residuals in the regimes it flew
    learnt = {k for k, rs in state.regimes.items() if not np.allclose(rs.mean, model.regimes[k].mean)}
    assert learnt
    det = _detector(model, state)
    assert det.updates == state.updates and not det.nominal
    assert all(np.allclose(det.stats[k].mu, state.regimes[k].mean) for k in learnt)
    fresh = _detector(model, None)
    assert fresh.updates == 0 and all(np.allclose(fresh.stats[k].mu, model.regimes[k].mean) for k in learnt)


@pytest.mark.slow
def test_the_quick_adapted_bench_measures_the_unadapted_detector_on_the_same_runs() -> None:
    from aura.lab.bench.cli import measure

    result = measure("detect", True, 1, adapted=True)
    assert result["adapted"] is True
    assert result["adaptation"]["vehicles"] == 1 and result["adaptation"]["updates_median"] > 0
    for name in ("chi2", "chi2_unadapted"):
        assert 0.0 <= result[name]["detection_rate"] <= 1.0
        assert result[name]["false_alarms"] >= 0
    assert result["detection_rate"] == result["chi2"]["detection_rate"]


def test_adapted_belongs_to_the_detector_bench_only() -> None:
    import typer

    from aura.lab.bench.cli import ADAPTED, measure

    assert ADAPTED == ("detect",)
    with pytest.raises(typer.BadParameter, match="--adapted belongs to detect"):
        measure("memory", True, 1, adapted=True)
