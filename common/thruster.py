"""The T200 thruster: Blue Robotics' published 16 V bollard-pull table, interpolated."""

import csv
import itertools
import math
from collections.abc import Iterable
from functools import lru_cache
from importlib.resources import files

KGF = 9.80665
TABLE_VOLTAGE = 16.0
# Thrust at 12 V is 0.707 (forward) and 0.712 (reverse) of that at 16 V: thrust ~ V^1.2.
VOLTAGE_EXPONENT = math.log(36.4 / 51.5) / math.log(12.0 / 16.0)


class T200:
    """Thrust (N) and current (A) against PWM (µs), linear in the table's 4 µs grid, zero in the deadband
    the table holds (1472..1528 µs at 16 V); both scale with battery voltage as V^1.2."""

    def __init__(self) -> None:
        pwm, thrust, current = _table()
        self.pwm = pwm
        self.thrust_n = thrust
        self.current_a = current
        self._p0 = pwm[0]
        self._step = pwm[1] - pwm[0]
        self._last = len(pwm) - 1

    def _locate(self, pwm: float) -> tuple[int, float]:
        x = (pwm - self._p0) / self._step
        if x <= 0.0:
            return 0, 0.0
        if x >= self._last:
            return self._last - 1, 1.0
        i = int(x)
        return i, x - i

    def at(self, pwm: float) -> tuple[float, float]:
        """Thrust (N) and current (A) at the table's voltage: one lookup for both, for the plant's loop."""
        i, w = self._locate(pwm)
        t, c = self.thrust_n, self.current_a
        return t[i] + w * (t[i + 1] - t[i]), c[i] + w * (c[i + 1] - c[i])

    def thrust(self, pwm: float, voltage: float = TABLE_VOLTAGE) -> float:
        i, w = self._locate(pwm)
        t = self.thrust_n
        return (t[i] + w * (t[i + 1] - t[i])) * voltage_scale(voltage)

    def current(self, pwm: float, voltage: float = TABLE_VOLTAGE) -> float:
        i, w = self._locate(pwm)
        c = self.current_a
        return (c[i] + w * (c[i + 1] - c[i])) * voltage_scale(voltage)


@lru_cache(maxsize=1)
def table() -> T200:
    return T200()


def draw(outputs: Iterable[float], voltage: float = TABLE_VOLTAGE) -> float:
    """The battery current (A) the thrusters draw at these outputs (µs), by the table."""
    t200 = table()
    return sum(t200.current(pwm, voltage) for pwm in outputs)


def voltage_scale(voltage: float) -> float:
    return float((max(voltage, 0.0) / TABLE_VOLTAGE) ** VOLTAGE_EXPONENT)


@lru_cache(maxsize=1)
def _table() -> tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]:
    text = (files("aura.common") / "data" / "t200_16v.csv").read_text("utf-8")
    rows = list(csv.DictReader(text.splitlines()))
    pwm = tuple(float(r["pwm_us"]) for r in rows)
    steps = {b - a for a, b in itertools.pairwise(pwm)}
    if len(steps) != 1:
        raise ValueError("t200_16v.csv must be on a uniform PWM grid")
    return (
        pwm,
        tuple(float(r["thrust_kgf"]) * KGF for r in rows),
        tuple(float(r["current_a"]) for r in rows),
    )
