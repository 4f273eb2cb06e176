"""Synthetic Telemetry pairs for the detector's tests: a real and a twin sample on the same `t`."""

from collections.abc import Callable

import numpy as np
import pytest

from aura.common.channels import CHANNELS
from aura.common.schemas import Reading, Telemetry
from aura.services.detector.model import Accumulator, NormativeModel, fit
from aura.services.detector.residuals import default_channels

CH = default_channels("vectored")
# A plausible residual spread per channel (rad, rad/s, m, m/s, µs).
STD = np.array([0.004, 0.004, 0.02, 0.01, 0.01, 0.015, 0.05, 0.03, 0.05, 0.05, 0.03,
                8.0, 8.0, 8.0, 8.0, 10.0, 10.0])

MakePair = Callable[..., tuple[Telemetry, Telemetry]]


def telemetry(t: float, values: dict[str, float], *, source: str = "real", mode: str = "ALT_HOLD",
              armed: bool = True, ages: dict[str, float] | None = None) -> Telemetry:
    readings = {}
    for name, v in values.items():
        ch = CHANNELS[name]
        readings[name] = Reading(value=v, msg=ch.mavlink_msg, field=ch.field, unit=ch.unit,
                                 age=(ages or {}).get(name, 0.0))
    return Telemetry(t=t, source=source, mode=mode, armed=armed, frame="vectored",  # type: ignore[arg-type]
                     values=readings)


def base_state() -> dict[str, float]:
    state = {name: 0.0 for name in CH}
    state.update(depth=5.0, heading=1.0, yaw=1.0, groundspeed=0.0)
    for n in range(1, 7):
        state[f"servo{n}"] = 1500.0
    return state


@pytest.fixture
def make_pair() -> MakePair:
    """make_pair(t, residual=array or None, mode=..., armed=..., depth=..., drop=[names], ages={...})."""

    def make(t: float, residual: np.ndarray | None = None, *, mode: str = "ALT_HOLD", armed: bool = True,
             depth: float = 5.0, drop: tuple[str, ...] = (), ages: dict[str, float] | None = None,
             twin_extra: dict[str, float] | None = None) -> tuple[Telemetry, Telemetry]:
        twin = base_state()
        twin["depth"] = depth
        twin.update(twin_extra or {})
        twin["heading"] = twin["yaw"] % (2 * np.pi)
        real = dict(twin)
        if residual is not None:
            for name, r in zip(CH, residual, strict=True):
                real[name] = twin[name] + float(r)
        real["heading"] = real["yaw"] % (2 * np.pi)
        for name in drop:
            real.pop(name, None)
        return (telemetry(t, real, mode=mode, armed=armed, ages=ages),
                telemetry(t, twin, source="twin", mode=mode, armed=armed))

    return make


@pytest.fixture
def model() -> NormativeModel:
    """A model fitted on Gaussian residuals with the spread above and some correlation."""
    rng = np.random.default_rng(7)
    mix = np.eye(len(CH)) + 0.3 * np.eye(len(CH), k=1)
    acc = Accumulator(len(CH))
    acc.add((rng.standard_normal((20000, len(CH))) @ mix.T) * STD)
    return fit(acc, CH, frame="vectored", twin_mode="pilot", reanchor="period=10s", shrinkage=0.0)


@pytest.fixture
def nominal() -> Callable[[int, int], np.ndarray]:
    """Residual rows drawn from the same distribution as `model`'s."""

    def draw(n: int, seed: int) -> np.ndarray:
        rng = np.random.default_rng(seed)
        mix = np.eye(len(CH)) + 0.3 * np.eye(len(CH), k=1)
        out: np.ndarray = (rng.standard_normal((n, len(CH))) @ mix.T) * STD
        return out

    return draw
