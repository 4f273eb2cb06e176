"""The development harness for commissioned models: it chooses on seeds the bench does not report on."""

import pytest

from aura.commission_model import ModelPolicy
from aura.lab.bench.commission_dev import run, summarise


def test_the_benchs_own_seed_is_refused() -> None:
    with pytest.raises(ValueError, match="bench"):
        run(1, seed=1000)


def test_each_policy_is_summed_over_the_same_runs() -> None:
    policies = {"a": ModelPolicy(), "b": ModelPolicy(fold_floor=True)}
    vehicle = {"widened": {"a": 2.0, "b": 1.0}, "said": {"a": ["widened 2x"], "b": []}, "runs": [
        {"pilot": "transit", "fault": False, "label": "nominal",
         "scored": {"a": (["vn", "vn", "yaw_rate"], None, 1800.0), "b": (["vn"], None, 1800.0)}},
        {"pilot": "yaw", "fault": True, "label": "thruster_failure",
         "scored": {"a": ([], 0.4, 36.0), "b": ([], None, 36.0)}},
    ]}
    got = summarise([vehicle, vehicle], policies)
    assert got["a"]["false_alarms"] == 6 and got["b"]["false_alarms"] == 2
    assert got["a"]["nominal_hours"] == pytest.approx(1.02)
    assert got["a"]["by_channel"] == {"vn": 4, "yaw_rate": 2} and got["a"]["by_profile"]["transit"] == 6
    assert (got["a"]["faults"], got["a"]["detected"], got["a"]["median_delay_s"]) == (2, 2, 0.4)
    assert (got["b"]["detected"], got["b"]["median_delay_s"]) == (0, None)
    assert got["a"]["widened"] == [2.0, 2.0]
    assert got["a"]["said"] == [["widened 2x"], ["widened 2x"]] and got["b"]["said"] == [[], []]
