"""`aura twin fit`: the vehicle's parameters identified from recorded logs by least squares.

The cost is the twin's own prediction error: the twin flies each log exactly as `aura twin` would (same
inputs, same re-anchoring, here every `horizon` seconds so that each window is a short free
prediction), and `scipy.optimize.least_squares` moves the parameters to shrink the normalised error of
the real measurements it predicts (attitude, rates, depth, climb, velocities and, in pilot mode, the
servo outputs). Each measurement counts once: only readings fresh in their sample (age at most
`fresh`) enter, so a 2 Hz SERVO_OUTPUT_RAW is not counted ten times.

The knobs, each mapped from a normalised variable in [-1, 1] so one finite-difference step suits all:
per-axis damping scales (linear and quadratic together), one added-mass scale, the thrust scale, the
buoyancy (N) and the centre of gravity's x and y offset (m). A weak prior holds each knob near the
starting set unless the data say otherwise. Each log is split in time: the first part is fitted, the
rest is held out and reported before and after.

What the logs can and cannot tell: buoyancy (the vertical outputs and the climb of a hovering vehicle),
the centre of gravity (the list), and the ratio of thrust to damping (speeds and rates at a command) are
well determined; thrust and damping separately only through accelerations (the inertia), which 2-10 Hz
telemetry barely sees, so fit those two together only from logs with brisk starts and stops.
"""

import dataclasses
import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import msgspec
import numpy as np

from aura.common.channels import PILOT_CHANNELS, SERVO_CHANNELS, wrap_angle
from aura.common.schemas import Telemetry
from aura.common.vehicle import Mixer, VehicleParams
from aura.common.vehicle.controller import rc_norm
from aura.services.twin.config import TwinSettings
from aura.services.twin.core import Twin

log = logging.getLogger("aura.twin.fit")

AXES = ("surge", "sway", "heave", "roll", "pitch", "yaw")
# Normalised residual: error / scale, per channel (SI, µs for servos).
SCALES: dict[str, float] = {
    "roll": 0.02, "pitch": 0.02, "yaw": 0.05, "roll_rate": 0.02, "pitch_rate": 0.02, "yaw_rate": 0.03,
    "depth": 0.05, "climb": 0.03, "vn": 0.05, "ve": 0.05, "vd": 0.03,
    **dict.fromkeys(SERVO_CHANNELS, 20.0),
}  # fmt: skip
ANGLES = frozenset({"roll", "pitch", "yaw"})


class FitError(ValueError):
    """A fit that cannot run: no usable samples, or an unknown knob."""


def detect_directions(logs: Sequence[Sequence[Telemetry]], params: VehicleParams, fresh: float = 0.1,
                      min_votes: int = 5) -> tuple[tuple[float, ...], list[str]]:
    """MOT_n_DIRECTION read off the logs: in armed MANUAL the outputs are the mixed sticks, so a motor
    whose output moves against its mix is reversed. Motors the logs do not move keep the parameter
    set's direction. Also says when outputs beyond the frame's motors move like a Heavy's verticals."""
    mixer = Mixer(params.frame)
    n = params.n_thrusters
    votes = [[0, 0] for _ in range(n)]  # [agree, against]
    extra_moving = 0
    for samples in logs:
        for s in samples:
            if s.mode != "MANUAL" or not s.armed:
                continue
            servo = [s.values.get(name) for name in SERVO_CHANNELS]
            pilot = [s.values.get(name) for name in PILOT_CHANNELS]
            if any(r is None or r.age > fresh for r in servo[:n]) or any(r is None or r.age > fresh for r in pilot):
                continue
            pitch, roll, throttle, yaw, forward, lateral = (rc_norm(r.value) for r in pilot if r is not None)
            expected = mixer.pwm((roll, pitch, yaw, throttle, forward, lateral))
            for i, (e, r) in enumerate(zip(expected, servo[:n], strict=True)):
                if r is not None and abs(e - 1500.0) > 15.0 and abs(r.value - 1500.0) > 15.0:
                    votes[i][0 if (e - 1500.0) * (r.value - 1500.0) > 0 else 1] += 1
            if any(r is not None and r.age <= fresh and abs(r.value - 1500.0) > 30.0 for r in servo[n:]):
                extra_moving += 1
    directions = list(params.directions)
    notes = []
    for i, (agree, against) in enumerate(votes):
        if agree + against >= min_votes and max(agree, against) >= 0.8 * (agree + against):
            directions[i] = 1.0 if agree > against else -1.0
    if directions != list(params.directions):
        notes.append("motor directions from the logs' MANUAL stretches: "
                     + " ".join(f"{i + 1}:{d:+.0f}" for i, d in enumerate(directions)))
    if extra_moving >= 3:
        notes.append(f"outputs beyond the {n} motors of frame {params.frame} move with the sticks: "
                     "is this a vectored_6dof (Heavy) vehicle?")
    return tuple(directions), notes


def _scale_damping(axis: int) -> Callable[[VehicleParams, float], VehicleParams]:
    def apply(p: VehicleParams, x: float) -> VehicleParams:
        k = math.exp(x)
        lin, quad = list(p.linear_damping), list(p.quadratic_damping)
        lin[axis] *= k
        quad[axis] *= k
        return dataclasses.replace(p, linear_damping=tuple(lin), quadratic_damping=tuple(quad))  # type: ignore[arg-type]

    return apply


def _added_mass(p: VehicleParams, x: float) -> VehicleParams:
    return dataclasses.replace(p, added_mass=tuple(a * math.exp(x) for a in p.added_mass))  # type: ignore[arg-type]


def _thrust(p: VehicleParams, x: float) -> VehicleParams:
    return dataclasses.replace(p, thrust_scale=p.thrust_scale * math.exp(x))


def _buoyancy(p: VehicleParams, x: float) -> VehicleParams:
    return dataclasses.replace(p, buoyancy=p.buoyancy + x)


def _cog(index: int) -> Callable[[VehicleParams, float], VehicleParams]:
    def apply(p: VehicleParams, x: float) -> VehicleParams:
        cog = list(p.cog)
        cog[index] += x
        return dataclasses.replace(p, cog=tuple(cog))  # type: ignore[arg-type]

    return apply


@dataclass(frozen=True)
class Knob:
    name: str
    span: float  # physical change at normalised ±1
    apply: Callable[[VehicleParams, float], VehicleParams]
    unit: str


KNOBS: dict[str, Knob] = {
    **{f"damping_{a}": Knob(f"damping_{a}", math.log(5.0), _scale_damping(i), "log scale") for i, a in enumerate(AXES)},
    "added_mass": Knob("added_mass", math.log(3.0), _added_mass, "log scale"),
    "thrust": Knob("thrust", math.log(1.5), _thrust, "log scale"),
    "buoyancy": Knob("buoyancy", 20.0, _buoyancy, "N"),  # an untrimmed BlueROV2 floats with ~1.4 kg (14 N)
    "cog_x": Knob("cog_x", 0.03, _cog(0), "m"),
    "cog_y": Knob("cog_y", 0.03, _cog(1), "m"),
}
DEFAULT_KNOBS = tuple(KNOBS)


def apply_knobs(base: VehicleParams, names: Sequence[str], z: Sequence[float] | np.ndarray) -> VehicleParams:
    p = base
    for name, value in zip(names, z, strict=True):
        knob = KNOBS[name]
        p = knob.apply(p, float(value) * knob.span)
    return p


@dataclass(frozen=True)
class Observation:
    sample: int
    channel: str
    value: float
    scale: float


class Problem:
    """The twin's normalised prediction error over some logs, as a function of the parameters."""

    def __init__(self, logs: Sequence[Sequence[Telemetry]], settings: TwinSettings, n_servos: int,
                 fresh: float = 0.12) -> None:
        servos = set(SERVO_CHANNELS[:n_servos])
        self.logs = [list(x) for x in logs]
        self.settings = settings
        self.observations: list[list[Observation]] = []
        for samples in self.logs:
            obs = []
            for i, s in enumerate(samples):
                for name, reading in s.values.items():
                    scale = SCALES.get(name)
                    if scale is None or reading.age > fresh or not math.isfinite(reading.value):
                        continue
                    if name.startswith("servo") and (settings.input == "servo" or name not in servos):
                        continue
                    obs.append(Observation(i, name, reading.value, scale))
            self.observations.append(obs)
        self.size = sum(len(o) for o in self.observations)
        self.evaluations = 0

    def residuals(self, params: VehicleParams) -> np.ndarray:
        self.evaluations += 1
        out = np.zeros(self.size)
        k = 0
        for samples, obs in zip(self.logs, self.observations, strict=True):
            twin = Twin(params, self.settings)
            preds = [twin.predict(s) for s in samples]
            for o in obs:
                p = preds[o.sample]
                if p is not None and not p.reanchored:
                    reading = p.values.get(o.channel)
                    if reading is not None:
                        d = reading.value - o.value
                        out[k] = (wrap_angle(d) if o.channel in ANGLES else d) / o.scale
                k += 1
        return out

    def channel_rms(self, r: np.ndarray) -> dict[str, float]:
        """RMS prediction error per channel, in the channel's own unit, from `residuals()`."""
        sums: dict[str, list[float]] = {}
        k = 0
        for obs in self.observations:
            for o in obs:
                sums.setdefault(o.channel, []).append(r[k] * o.scale)
                k += 1
        return {name: float(np.sqrt(np.mean(np.square(v)))) for name, v in sorted(sums.items())}


@dataclass
class FitReport:
    params: VehicleParams
    knobs: dict[str, float]  # physical value of each knob's change
    before: dict[str, float]  # held-out RMS per channel with the starting parameters
    after: dict[str, float]  # held-out RMS per channel with the fitted ones
    cost_before: float  # held-out mean squared normalised error
    cost_after: float
    evaluations: int
    fit_samples: int
    holdout_samples: int
    notes: list[str] = dataclasses.field(default_factory=list)
    # Each knob's standard error (its physical unit), from the fit's Jacobian and residual spread; and the
    # knobs the fit pushed to a bound of their range (what the logs would have wanted lies beyond it).
    std: dict[str, float] = dataclasses.field(default_factory=dict)
    at_bound: list[str] = dataclasses.field(default_factory=list)

    def summary(self) -> str:
        lines = [f"fitted {self.params.name} on {self.fit_samples} samples, {self.evaluations} twin runs; "
                 f"held out {self.holdout_samples} samples"]
        lines += [f"  note: {note}" for note in self.notes]
        lines += [f"  {name:16s} {value:+.4g} ({KNOBS[name].unit})"
                  + (f" +- {self.std[name]:.2g}" if name in self.std else "")
                  + (" AT ITS BOUND" if name in self.at_bound else "") for name, value in self.knobs.items()]
        lines.append(f"  held-out normalised cost: {self.cost_before:.4g} before, {self.cost_after:.4g} after")
        for name in self.before:
            after = self.after.get(name, math.nan)
            lines.append(f"  held-out RMS {name:12s} {self.before[name]:10.4g} before {after:10.4g} after")
        return "\n".join(lines)


def split(samples: Sequence[Telemetry], holdout: float) -> tuple[list[Telemetry], list[Telemetry]]:
    """The first (1 - holdout) of a log's time for the fit, the rest held out."""
    if not samples:
        return [], []
    t0, t1 = samples[0].t, samples[-1].t
    cut = t1 - holdout * (t1 - t0)
    return [s for s in samples if s.t < cut], [s for s in samples if s.t >= cut]


def fit(
    logs: Sequence[Sequence[Telemetry]],
    start: VehicleParams,
    *,
    settings: TwinSettings | None = None,
    knobs: Sequence[str] = DEFAULT_KNOBS,
    holdout: float = 0.3,
    horizon: float = 5.0,
    max_evaluations: int = 200,
    prior: float = 0.05,
    tolerance: float = 1e-3,
) -> FitReport:
    """Fit `knobs` of `start` to `logs` (each a time-ordered list of real samples)."""
    from scipy.optimize import least_squares

    unknown = [k for k in knobs if k not in KNOBS]
    if unknown:
        raise FitError(f"unknown knobs {unknown}; valid: {', '.join(KNOBS)}")
    if not 0.0 < holdout < 1.0:
        raise FitError("holdout must be between 0 and 1")
    if not horizon > 0.0:
        raise FitError("horizon must be positive (seconds of free prediction)")
    directions, notes = detect_directions(logs, start)
    notes = list(notes)
    for note in notes:
        log.warning("%s", note)
    start = dataclasses.replace(start, motor_direction=directions)
    base = settings or TwinSettings()
    fit_settings = msgspec.structs.replace(base, reanchor_period=horizon, reanchor_min_interval=min(1.0, horizon),
                                       max_gap=max(base.max_gap, min(1.0, horizon)), log_interval=3600.0)
    parts = [split(samples, holdout) for samples in logs]
    train = Problem([p[0] for p in parts if p[0]], fit_settings, start.n_thrusters)
    test = Problem([p[1] for p in parts if p[1]], fit_settings, start.n_thrusters)
    if train.size == 0 or test.size == 0:
        raise FitError("no usable samples in the logs (are they empty, or of another vehicle?)")
    names = list(knobs)
    twin_log = logging.getLogger("aura.twin")
    level = twin_log.level
    twin_log.setLevel(logging.ERROR)  # the fit replays each log many times: its warnings were said once
    try:
        before_r = test.residuals(start)
        # A weak prior toward the starting set: directions the logs cannot tell apart (thrust against
        # damping when accelerations are barely seen) stay where they started instead of wandering.
        weight = prior * math.sqrt(train.size)

        def cost(z: np.ndarray) -> np.ndarray:
            return np.concatenate([train.residuals(apply_knobs(start, names, z)), weight * z])

        result = least_squares(
            cost,
            np.zeros(len(names)),
            bounds=(-1.0, 1.0),
            diff_step=0.01,
            loss="soft_l1",
            max_nfev=max_evaluations,
            x_scale=1.0,
            ftol=tolerance,
            xtol=tolerance,
        )
        fitted = apply_knobs(start, names, result.x)
        fitted = dataclasses.replace(
            fitted, name=f"{start.name}~fitted",
            description=f"{start.name} fitted by aura twin fit to {len(logs)} log(s): "
            + ", ".join(f"{n} {v * KNOBS[n].span:+.4g}" for n, v in zip(names, result.x, strict=True)),
        )
        after_r = test.residuals(fitted)
        std, at_bound, ill = _uncertainty(result, names)
        for name in at_bound:
            notes.append(f"{name} ran to its bound ({KNOBS[name].span * np.sign(result.x[names.index(name)]):+.3g} "
                         f"{KNOBS[name].unit}): the logs want it beyond the range the fit allows; its value is a bound")
        for name in ill:
            notes.append(f"{name} is ill-determined by these logs (standard error {std[name]:.2g} {KNOBS[name].unit}, "
                         "over a quarter of its range): fly manoeuvres that exercise it, or leave it out")
        if np.mean(np.square(after_r)) > np.mean(np.square(before_r)):
            notes.append("the fitted set predicts the held-out part worse than the starting one: these logs do not "
                         "determine all these knobs (fit fewer, or give logs with more varied manoeuvres)")
        report = FitReport(
            params=fitted,
            knobs={n: float(v * KNOBS[n].span) for n, v in zip(names, result.x, strict=True)},
            before=test.channel_rms(before_r),
            after=test.channel_rms(after_r),
            cost_before=float(np.mean(np.square(before_r))),
            cost_after=float(np.mean(np.square(after_r))),
            evaluations=train.evaluations,
            fit_samples=sum(len(x) for x in train.logs),
            holdout_samples=sum(len(x) for x in test.logs),
            notes=notes,
            std=std,
            at_bound=at_bound,
        )
    finally:
        twin_log.setLevel(level)
    return report


# A knob whose normalised value passes this is at its bound; one whose normalised standard error passes
# ILL_DETERMINED (a quarter of its range either side) is not told by the logs.
AT_BOUND = 0.97
ILL_DETERMINED = 0.25


def _uncertainty(result: Any, names: Sequence[str]) -> tuple[dict[str, float], list[str], list[str]]:
    """Standard errors from the Jacobian (Gauss-Newton: (JᵀJ)⁻¹ times the residual variance), the knobs at a
    bound, and the knobs the logs leave ill-determined."""
    jac = np.asarray(result.jac)
    m, n = jac.shape
    variance = 2.0 * float(result.cost) / max(1, m - n)
    try:
        cov = np.linalg.pinv(jac.T @ jac) * variance
    except np.linalg.LinAlgError:
        cov = np.full((n, n), np.inf)
    z_std = np.sqrt(np.maximum(np.diag(cov), 0.0))
    std = {name: float(z_std[i] * KNOBS[name].span) for i, name in enumerate(names)}
    at_bound = [name for i, name in enumerate(names) if abs(result.x[i]) >= AT_BOUND]
    ill = [name for i, name in enumerate(names) if not z_std[i] <= ILL_DETERMINED and name not in at_bound]
    return std, at_bound, ill


def fit_logs(paths: Sequence[str], start: VehicleParams, *, holdout: float = 0.3,
             settings: TwinSettings | None = None, knobs: Sequence[str] = DEFAULT_KNOBS,
             max_evaluations: int = 200, horizon: float = 5.0) -> FitReport:
    """`aura twin fit LOG...`: read each .tlog and fit."""
    from aura.services.twin.tlog import read_tlog

    logs = []
    for path in paths:
        tlog = read_tlog(path)
        log.info("%s: %d samples (%s)", path, len(tlog.samples),
                 ", ".join(f"{k} {v}" for k, v in tlog.counts.most_common(6)))
        logs.append(tlog.samples)
    return fit(logs, start, settings=settings, knobs=knobs, holdout=holdout, max_evaluations=max_evaluations,
               horizon=horizon)
