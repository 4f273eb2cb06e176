"""ArduSub's AP_Motors6DOF mixer for the `vectored` and `vectored_6dof` frames."""

# Factors per motor: roll, pitch, yaw, throttle, forward, lateral (AP_Motors6DOF::setup_motors).
Factors = tuple[float, float, float, float, float, float]

_HORIZONTAL: tuple[Factors, ...] = (
    (0.0, 0.0, 1.0, 0.0, -1.0, 1.0),
    (0.0, 0.0, -1.0, 0.0, -1.0, -1.0),
    (0.0, 0.0, -1.0, 0.0, 1.0, 1.0),
    (0.0, 0.0, 1.0, 0.0, 1.0, -1.0),
)
FRAMES: dict[str, tuple[Factors, ...]] = {
    "vectored": (
        *_HORIZONTAL,
        (1.0, 0.0, 0.0, -1.0, 0.0, 0.0),
        (-1.0, 0.0, 0.0, -1.0, 0.0, 0.0),
    ),
    "vectored_6dof": (
        *_HORIZONTAL,
        (1.0, -1.0, 0.0, -1.0, 0.0, 0.0),
        (-1.0, -1.0, 0.0, -1.0, 0.0, 0.0),
        (1.0, 1.0, 0.0, -1.0, 0.0, 0.0),
        (-1.0, 1.0, 0.0, -1.0, 0.0, 0.0),
    ),
}
PWM_NEUTRAL = 1500.0
PWM_RANGE = 400.0
PWM_MIN = 1100.0
PWM_MAX = 1900.0


def frame_factors(frame: str) -> tuple[Factors, ...]:
    try:
        return FRAMES[frame]
    except KeyError:
        raise ValueError(f"frame {frame!r} unknown; valid: {', '.join(FRAMES)}") from None


class Mixer:
    """Six axis demands in [-1, 1] to motor outputs and servo PWMs, as AP_Motors6DOF does."""

    def __init__(self, frame: str, direction: tuple[float, ...] | None = None) -> None:
        self.frame = frame
        self.factors = frame_factors(frame)
        # MOT_n_DIRECTION: SERVO_OUTPUT_RAW includes it, so the plant never sees it.
        self.direction = direction or (1.0,) * len(self.factors)
        if len(self.direction) != len(self.factors):
            raise ValueError(f"frame {frame} has {len(self.factors)} motors")

    def outputs(self, demand: tuple[float, float, float, float, float, float]) -> list[float]:
        """roll, pitch, yaw, throttle, forward, lateral → each motor's output in [-1, 1]."""
        r, p, y, t, f, lat = demand
        out = []
        for (fr, fp, fy, ft, ff, fl), d in zip(self.factors, self.direction, strict=True):
            v = d * (fr * r + fp * p + fy * y + ft * t + ff * f + fl * lat)
            out.append(-1.0 if v < -1.0 else (1.0 if v > 1.0 else v))
        return out

    def pwm(self, demand: tuple[float, float, float, float, float, float]) -> list[float]:
        return [output_to_pwm(o) for o in self.outputs(demand)]


def output_to_pwm(out: float) -> float:
    pwm = PWM_NEUTRAL + PWM_RANGE * out
    return PWM_MIN if pwm < PWM_MIN else (PWM_MAX if pwm > PWM_MAX else pwm)
