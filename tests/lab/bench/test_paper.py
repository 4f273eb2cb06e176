"""`aura bench paper` on a small scenario file: the protocol runs on the real parts and checks for leaks."""

from pathlib import Path

import pytest

from aura.common.schemas import Anomaly, Confirmation, DialogTurn, StatusText, Telemetry
from aura.lab.bench.paper import Recorder, ScenarioSpec, evaluate, load_scenarios

SCENARIOS = """
[[priming]]
fault = "buoyancy_loss:mass=0.8"
profile = "hover"
seed = 7101

[[validation]]
fault = "buoyancy_loss:mass=1.2"
profile = "hover"
seed = 7201
"""


def test_a_primed_memory_makes_the_second_encounter_more_specific(tmp_path: Path) -> None:
    path = tmp_path / "scenarios.toml"
    path.write_text(SCENARIOS)
    result = evaluate(load_scenarios(path), show_progress=False)
    assert result["truth_leaks"] == []
    assert result["priming"][0]["confirmed"] == "buoyancy_loss"
    assert result["priming"][0]["case"]
    assert result["unprimed"] is None
    row = result["classes"]["vertical_motion"]
    assert row["n_first"] == row["n_post"] == 1
    css_first, css_post = result["css_first"], result["css_post"]
    assert css_first is not None and css_post is not None and css_post >= css_first
    turns_first, turns_post = result["turns_first"], result["turns_post"]
    assert turns_first is not None and turns_post is not None and turns_post <= turns_first
    assert result["backend_share"] == {"rules": 1.0}
    first, post = (r for r in result["runs"] if r["phase"] != "priming")
    assert first["cases"] == [] and post["cases"][0][0] == "buoyancy_loss"  # the primed case, retrieved
    assert post["suspected"] is not None and post["suspected"][0] == "buoyancy_loss"
    assert post["turns"] == row["turns_post"]
    assert row["undetected_post"] == 0 and row["css_post_all_runs"] == row["css_post"]
    assert result["undetected"] == []


def test_the_leak_check_finds_the_injected_fault_in_what_the_agents_see() -> None:
    spec = ScenarioSpec(fault="tether_snag:force=40,azimuth=90")
    clean = Recorder()
    clean.put("aura/telemetry/real", Telemetry(t=1.0))
    assert clean.leaks(spec.secrets()) == []
    leaky = Recorder()
    leaky.put("aura/anomaly", Anomaly(id="a1", onset_t=1, detected_t=1, md2=1, threshold=1, dof=1, p_value=0.5,
                                      mode="tether_snag"))
    leaky.prompts.append("the vehicle has force=40 on it")
    found = leaky.leaks(spec.secrets())
    assert any("label 'tether_snag'" in leak for leak in found)
    assert any("'force=40'" in leak for leak in found)


def test_the_operators_own_words_for_a_new_cause_are_no_leak_but_from_the_vehicle_they_are() -> None:
    words = "water in the camera tube"
    spec = ScenarioSpec(fault="buoyancy_loss:mass=0.9", truth="camera_tube_flooded", description=words)
    said = Recorder()
    said.put("aura/dialog/s1/operator", DialogTurn(session="s1", turn=1, who="operator", kind="confirm",
                                                   text=f"Found it: {words}.", confirm=Confirmation(
                                                       label="camera_tube_flooded", description=words, new=True)))
    assert said.leaks(spec.secrets()) == []
    vehicle = Recorder()
    vehicle.put("aura/telemetry/real", Telemetry(t=1.0, statustext=[StatusText(t=1.0, severity=6, text=words)]))
    assert any(repr(words) in leak for leak in vehicle.leaks(spec.secrets()))


def test_a_scenario_the_simulator_would_refuse_is_a_clear_error(tmp_path: Path) -> None:
    path = tmp_path / "bad.toml"
    path.write_text('[[priming]]\nfault = "gremlins:count=3"\n[[validation]]\nfault = "buoyancy_loss"\n')
    with pytest.raises(ValueError, match="gremlins"):
        load_scenarios(path)
    # a fault outside the taxonomy needs a class, and findings must be the catalogue's answers
    path.write_text('[[priming]]\nfault = "ballast_lost"\ntruth = "weight_lost"\n'
                    '[[validation]]\nfault = "buoyancy_loss"\n')
    with pytest.raises(ValueError, match="give one as class"):
        load_scenarios(path)
    path.write_text('[[priming]]\nfault = "buoyancy_loss"\nfindings = { leak_check = "damp" }\n'
                    '[[validation]]\nfault = "buoyancy_loss"\n')
    with pytest.raises(ValueError, match="leak_check = 'damp'"):
        load_scenarios(path)


def test_priming_sessions_that_left_no_case_are_named_with_the_reason() -> None:
    from aura.lab.bench.paper import Outcome, unprimed

    raised = Outcome(ScenarioSpec(fault="buoyancy_loss:mass=0.8", profile="hover"), "priming", detected=True,
                     case_id="c-1")
    assert unprimed([raised, Outcome(raised.spec, "first", detected=False)]) is None
    missed = Outcome(ScenarioSpec(fault="thruster_degradation:thruster=2,efficiency=0.3", profile="yaw"), "priming")
    unconfirmed = Outcome(ScenarioSpec(fault="water_current:speed=0.3", profile="hover"), "priming", detected=True)
    warning = unprimed([raised, missed, unconfirmed])
    assert warning is not None
    assert warning.startswith("2 of 3 priming sessions left no case")
    assert "measured with 1" in warning
    assert "thruster_degradation:thruster=2,efficiency=0.3 (yaw): not raised by the detector" in warning
    assert "water_current:speed=0.3 (hover): not confirmed in the dialog" in warning
