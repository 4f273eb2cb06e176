"""The numeric signature: magnitude- and side-invariant, built from the anomaly payload alone."""

import math
import random

import pytest

from aura.common.schemas import Anomaly, SignatureEntry
from aura.lab.fakes import synthetic
from aura.services.memory.signature import channel_of, load_spec, signature_of


def cosine(a: list[float], b: list[float]) -> float:
    return sum(x * y for x, y in zip(a, b, strict=True))


def base(**kw: object) -> Anomaly:
    fields: dict[str, object] = dict(id="a", onset_t=1.0, detected_t=2.0, md2=30.0, threshold=20.0, dof=10,
                                     p_value=0.01)
    fields.update(kw)
    return Anomaly(**fields)  # type: ignore[arg-type]


def test_vector_is_unit_length_with_the_spec_dimension() -> None:
    sig = signature_of(base(contributions={"servo1": 0.6, "heading": 0.4}))
    assert sig.vector is not None
    assert len(sig.vector) == load_spec().dimension
    assert math.isclose(sum(v * v for v in sig.vector), 1.0, rel_tol=1e-9)


def test_side_invariance_one_thruster_or_its_mirror() -> None:
    left = signature_of(base(contributions={"servo1": 0.5, "yaw_rate": 0.3, "heading": 0.2}))
    right = signature_of(base(contributions={"servo4": 0.5, "yaw_rate": 0.3, "heading": 0.2}))
    assert left.vector is not None and right.vector is not None
    assert cosine(left.vector, right.vector) == pytest.approx(1.0)


def test_magnitude_invariance_from_deviations_alone() -> None:
    def entries(size: float) -> list[SignatureEntry]:
        return [SignatureEntry(channel="servo2", mavlink_msg="SERVO_OUTPUT_RAW", field="servo2_raw", unit="us",
                               expected=1500, observed=1500 + 100 * size, deviation=100 * size),
                SignatureEntry(channel="heading", mavlink_msg="VFR_HUD", field="heading", unit="deg",
                               expected=10, observed=10 - 5 * size, deviation=-5 * size)]
    small, large = signature_of(base(signature=entries(1.0))), signature_of(base(signature=entries(6.0)))
    assert small.vector is not None and large.vector is not None
    assert cosine(small.vector, large.vector) == pytest.approx(1.0)


def test_a_thruster_fault_and_a_depth_fault_are_far_apart() -> None:
    rng = random.Random(3)
    thruster = signature_of(synthetic.anomaly(synthetic.primed_draw("thruster_failure", rng), rng))
    depth = signature_of(synthetic.anomaly(synthetic.primed_draw("depth_sensor_drift", rng), rng))
    assert thruster.vector is not None and depth.vector is not None
    assert cosine(thruster.vector, depth.vector) < 0.5


def test_held_out_draws_land_nearer_their_own_class() -> None:
    rng = random.Random(11)
    labels = synthetic.labels()
    primed = {lab: [signature_of(synthetic.anomaly(synthetic.primed_draw(lab, rng), rng)).vector for _ in range(5)]
              for lab in labels}
    wins = 0
    for lab in labels:
        query = signature_of(synthetic.anomaly(synthetic.held_out_draw(lab, rng), rng)).vector
        assert query is not None
        best = max(labels, key=lambda other: max(cosine(query, v) for v in primed[other] if v is not None))
        wins += best == lab
    assert wins >= len(labels) - 2


def test_mavlink_names_resolve_to_channels() -> None:
    assert channel_of("SERVO_OUTPUT_RAW.servo3_raw") == "servo3"
    assert channel_of("x", "GLOBAL_POSITION_INT", "relative_alt") == "depth"
    a = signature_of(base(contributions={"SERVO_OUTPUT_RAW.servo3_raw": 1.0}))
    b = signature_of(base(contributions={"servo3": 1.0}))
    assert a.vector == b.vector


def test_non_finite_values_are_left_out_and_counted() -> None:
    sig = signature_of(base(contributions={"servo1": float("nan"), "heading": 1.0}))
    assert sig.skipped == 1
    assert sig.vector is not None
    assert sig.shares["heading"] == pytest.approx(1.0)


def test_an_anomaly_that_names_no_channel_has_no_vector() -> None:
    sig = signature_of(base())
    assert sig.vector is None
    assert sig.text == ""


def test_words_name_the_dominant_groups_and_mode() -> None:
    sig = signature_of(base(contributions={"heading": 0.5, "yaw": 0.5}, mode="ALT_HOLD"))
    assert "compass" in sig.text
    assert "alt_hold" in sig.text
    assert "thruster" not in sig.text
