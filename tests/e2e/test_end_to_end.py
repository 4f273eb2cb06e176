"""One fault end to end with every service as a real process on loopback, then a similar one.

The diagnosis of the first dive must land in memory, and the second dive's anomaly must retrieve it.
"""

from pathlib import Path

import pytest

from aura.demo import DIVES, run_demo


@pytest.mark.integration
@pytest.mark.slow
@pytest.mark.timeout(400)
def test_a_confirmed_fault_is_retrieved_the_next_time(tmp_path: Path) -> None:
    first, second = run_demo(tmp_path, dives=DIVES, speed=4.0, timeout=120.0)

    assert first.anomaly is not None, "the detector raised no anomaly for the first fault"
    assert first.ack is not None, "the first diagnosis was not stored"
    assert first.diagnosis is not None
    assert first.diagnosis.root_cause is not None
    assert first.diagnosis.root_cause.label == first.dive.truth
    assert (tmp_path / "memory").is_dir()

    assert second.characterisation is not None, "Agent A did not characterise the second anomaly"
    retrieved = [case.case_id for case in second.characterisation.retrieved]
    assert first.ack.case_id in retrieved, f"the first case {first.ack.case_id} was not retrieved: {retrieved}"
    assert second.ack is not None
    assert second.turns < first.turns, "the second dive's dialog was no shorter than the first's"
