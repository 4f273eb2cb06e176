"""A twin that flies on the vehicle's own attitude (`[twin] follow`): its attitude dynamics are not trusted."""

import dataclasses
import math
from collections.abc import Iterator

import pytest

from aura.common.channels import wrap_angle
from aura.common.schemas import Telemetry
from aura.common.vehicle import load_params
from aura.services.twin.config import TwinSettings
from aura.services.twin.core import Twin
from aura.sim.link_model import FAST_RATES, LinkModel
from aura.sim.sensors import QUIET
from aura.sim.simulation import Simulation

BASE = load_params("bluerov2")

ATTITUDE = ["roll", "pitch", "roll_rate", "pitch_rate"]
# The centre of buoyancy 4 cm forward of where the vehicle has it: a pitching moment the vehicle lacks.
WRONG = dataclasses.replace(BASE, cob=(0.04, BASE.cob[1], BASE.cob[2]))


def real_stream(seconds: float) -> Iterator[Telemetry]:
    """The simulator's BlueROV2 flying its mission, as a 50 Hz link gives it."""
    link = LinkModel(frame="vectored", rates=FAST_RATES, publish_hz=50.0)
    for sample in Simulation(BASE, pilot="mission", seed=1, noise=QUIET).run(seconds):
        if (tel := link(sample)) is not None:
            yield tel


def worst(twin: Twin, name: str, seconds: float = 40.0) -> float:
    errors = []
    for real in real_stream(seconds):
        pred = twin.predict(real)
        if pred is None or pred.reanchored or name not in real.values:
            continue
        d = pred.values[name].value - real.values[name].value
        errors.append(abs(wrap_angle(d) if name in ("roll", "pitch") else d))
    return max(errors)


def test_following_the_attitude_keeps_a_twin_of_the_wrong_geometry_level_with_its_vehicle() -> None:
    own = worst(Twin(WRONG, TwinSettings(input="servo")), "pitch")
    followed = worst(Twin(WRONG, TwinSettings(input="servo", follow=ATTITUDE)), "pitch")
    assert own > math.radians(10.0)  # on its own the wrong twin pitches away between re-anchors
    assert followed < math.radians(2.0)
    # The translation it predicts is the better for it: its thrust points where the vehicle's does.
    assert worst(Twin(WRONG, TwinSettings(input="servo", follow=ATTITUDE)), "depth") < worst(
        Twin(WRONG, TwinSettings(input="servo")), "depth")


def test_following_leaves_the_twin_as_it_was_on_the_channels_it_does_not_follow() -> None:
    twin = Twin(BASE, TwinSettings(input="servo", follow=["pitch"]))
    for real in real_stream(5.0):
        twin.predict(real)
        s = twin.plant.state()
        pitch = real.values.get("pitch")
        if pitch is not None and pitch.age <= twin.settings.max_age:
            assert s.pitch == pytest.approx(pitch.value, abs=1e-6)
    assert twin.stats["reanchor:scheduled"] == 0  # following is not re-anchoring


def test_follow_names_only_attitude_channels() -> None:
    with pytest.raises(ValueError, match="follow: unknown channels"):
        TwinSettings(follow=["depth"])
