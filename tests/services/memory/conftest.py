"""Fixtures for memory's tests: a memory in a temporary data directory, and diagnoses built by hand."""

import random
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from aura.common.schemas import (
    Anomaly,
    CharacterisationSummary,
    Confirmation,
    Diagnosis,
    DialogTurn,
    RootCause,
    SignatureEntry,
)
from aura.lab.fakes import synthetic
from aura.services.memory.config import MemorySettings
from aura.services.memory.core import Memory

MakeDiagnosis = Callable[..., Diagnosis]


@pytest.fixture
def settings(tmp_path: Path) -> MemorySettings:
    # The knowledge corpus is indexed only where a test asks for it (it takes most of a second).
    return MemorySettings(data_dir=str(tmp_path / "memory"), auto_index=False)


@pytest.fixture
def memory(settings: MemorySettings) -> Iterator[Memory]:
    mem = Memory(settings)
    assert mem.open(), mem.store_error
    yield mem
    mem.close()


def hand_anomaly(anomaly_id: str = "a-hand", servo: int = 3, size: float = 1.0) -> Anomaly:
    """A dead horizontal thruster as a detector would report it, in the vehicle's MAVLink terms."""
    return Anomaly(
        id=anomaly_id, t=120.0, onset_t=118.0, detected_t=120.0, md2=40.0 * size, threshold=22.5, dof=20,
        p_value=0.001,
        contributions={f"servo{servo}": 0.45, "yaw_rate": 0.25, "heading": 0.15, "yaw": 0.1, "roll": 0.05},
        signature=[
            SignatureEntry(channel=f"servo{servo}", mavlink_msg="SERVO_OUTPUT_RAW", field=f"servo{servo}_raw",
                           unit="us", expected=1599.0, observed=1599.0 + 80.0 * size, deviation=80.0 * size),
            SignatureEntry(channel="heading", mavlink_msg="VFR_HUD", field="heading", unit="deg",
                           expected=90.0, observed=90.0 + 12.0 * size, deviation=12.0 * size),
            SignatureEntry(channel="yaw_rate", mavlink_msg="ATTITUDE", field="yawspeed", unit="rad/s",
                           expected=0.0, observed=0.2 * size, deviation=0.2 * size),
        ],
        mode="STABILIZE", frame="vectored",
    )


@pytest.fixture
def make_diagnosis() -> MakeDiagnosis:
    def make(label: str = "thruster_failure", session: str = "s1", *, anomaly: Anomaly | None = None,
             false_alarm: bool = False, lesson: str | None = None, new: bool = False,
             description: str | None = None, last_word: str = "confirm", seed: int = 0,
             pattern: str | None = None) -> Diagnosis:
        if anomaly is None:
            rng = random.Random(seed)
            shape = pattern or (label if label in synthetic.labels() else "thruster_failure")
            anomaly = synthetic.anomaly(synthetic.primed_draw(shape, rng), rng, anomaly_id=f"a-{session}")
        turns = [DialogTurn(session=session, turn=0, who="agent", kind="hypotheses", text="ranked causes")]
        if last_word == "confirm":
            turns.append(DialogTurn(session=session, turn=1, who="operator", kind="confirm", text="yes",
                                    confirm=Confirmation(label=label, description=description, new=new)))
        else:
            turns.append(DialogTurn(session=session, turn=1, who="operator", kind=last_word, text="no"))  # type: ignore[arg-type]
        return Diagnosis(
            session=session, t=200.0, anomaly=anomaly, turns=2, transcript=turns, false_alarm=false_alarm,
            root_cause=None if false_alarm else RootCause(label=label, text=f"operator confirmed {label}",
                                                          description=description, new=new),
            first_characterisation=CharacterisationSummary(text="outputs uneven", backend="rules (deterministic)"),
            corrected_characterisation=lesson if lesson is not None else f"Lesson: it was {label.replace('_', ' ')}.",
        )

    return make
