"""The normative residual model: mean, regularised positive-definite covariance, and what it was made for.

A model is a JSON file (`aura.normative/1`). Its metadata name the state vector, the frame, the twin's
mode and its re-anchoring policy: residuals mean different things under another twin set-up, so a
detector refuses a file made for another one instead of raising alarms from the wrong statistics.
"""

import datetime as dt
import math
from collections.abc import Mapping, Sequence
from importlib.resources import files
from pathlib import Path
from typing import Annotated

import msgspec
import numpy as np

from aura.services.detector.regimes import regime_names
from aura.services.detector.residuals import check_heading
from aura.services.detector.response import ResponseStats

FORMAT = "aura.normative/1"


class ModelError(ValueError):
    """A model file that cannot be used: unreadable, singular, or made for another set-up."""


class Accumulator:
    """Running sums of residual vectors (complete ones only), mergeable across runs and processes."""

    def __init__(self, dim: int) -> None:
        self.n = 0
        self.sum = np.zeros(dim)
        self.outer = np.zeros((dim, dim))

    def add(self, residuals: np.ndarray) -> int:
        """Add rows of a (samples, dim) array; rows with a missing channel are skipped. Returns rows used."""
        r = np.atleast_2d(residuals)
        r = r[np.isfinite(r).all(axis=1)]
        self.n += len(r)
        self.sum += r.sum(axis=0)
        self.outer += r.T @ r
        return len(r)

    @classmethod
    def from_moments(cls, n: int, mean: np.ndarray, cov: np.ndarray) -> "Accumulator":
        acc = cls(len(mean))
        acc.n = n
        acc.sum = mean * n
        acc.outer = cov * (n - 1) + n * np.outer(mean, mean)
        return acc

    @classmethod
    def from_model(cls, model: "NormativeModel") -> dict[str, "Accumulator"]:
        """The sums a model stands for (pooled as "pooled", and per regime), to refine it with more data."""
        n = model.provenance.samples
        if n < 2:
            raise ModelError("the model does not record how many samples made it: cannot refine it")
        out = {"pooled": cls.from_moments(n, model.mu, model.sigma)}
        for name, rs in model.regimes.items():
            if rs.samples >= 2:
                out[name] = cls.from_moments(rs.samples, np.asarray(rs.mean), np.asarray(rs.covariance))
        return out

    def merge(self, other: "Accumulator") -> None:
        self.n += other.n
        self.sum += other.sum
        self.outer += other.outer

    def moments(self) -> tuple[np.ndarray, np.ndarray]:
        if self.n < 2:
            raise ModelError("too few complete residual samples to estimate a covariance")
        mean = self.sum / self.n
        cov = (self.outer - self.n * np.outer(mean, mean)) / (self.n - 1)
        return mean, (cov + cov.T) / 2.0


class Provenance(msgspec.Struct, kw_only=True):
    """How the model was made, enough to make it again."""

    source: str = "simulation"  # "simulation", "logs", or "simulation+logs"
    command: str = ""
    seed: int | None = None
    runs: int = 0
    seconds_per_run: float = 0.0
    profiles: list[str] = []
    vehicles: str = ""  # e.g. "bluerov2 randomised"
    logs: list[str] = []
    samples: int = 0
    rate_hz: float = 0.0
    created: str = ""
    aura_version: str = ""


class RegimeStats(msgspec.Struct, kw_only=True):
    """The residual mean and covariance within one operating regime (see `regimes`)."""

    mean: list[float]
    covariance: list[list[float]]
    samples: int = 0


def _validate(what: str, n: int, mean: list[float], covariance: list[list[float]]) -> None:
    if len(mean) != n or len(covariance) != n or any(len(row) != n for row in covariance):
        raise ValueError(f"{what}: mean and covariance must match the {n} channels")
    values = [*mean, *(x for row in covariance for x in row)]
    if not all(math.isfinite(x) for x in values):
        raise ValueError(f"{what}: mean and covariance must be finite")
    cov = np.asarray(covariance)
    if not np.allclose(cov, cov.T, rtol=1e-9, atol=1e-12):
        raise ValueError(f"{what}: covariance must be symmetric")
    try:
        np.linalg.cholesky(cov)
    except np.linalg.LinAlgError:
        raise ValueError(f"{what}: covariance is not positive definite") from None


class NormativeModel(msgspec.Struct, kw_only=True, forbid_unknown_fields=False):
    format: str = FORMAT
    channels: list[str]
    frame: str
    twin_mode: str
    reanchor: str
    mean: list[float]  # pooled over every regime: used when the regime is unknown
    covariance: list[list[float]]
    # Per operating regime of the pilot's commands (steady, manoeuvre, transient); may be empty.
    regimes: dict[str, RegimeStats] = {}
    transient_s: Annotated[float, msgspec.Meta(ge=0.0)] = 2.0
    phase_edges: list[float] = []  # bins of time since the twin's last re-anchor (s); empty: no phases
    # How the heading residual was built (services/detector/residuals.py); files before it took it as it is.
    heading: str = "integrated"
    deadband_us: Annotated[float, msgspec.Meta(gt=0.0)] = 25.0
    shrinkage: Annotated[float, msgspec.Meta(ge=0.0, le=1.0)] = 0.0
    min_std: dict[str, float] = {}
    provenance: Provenance = msgspec.field(default_factory=Provenance)
    # The response test's statistics per axis (services/detector/response.py), from commissioning; empty: silent.
    responses: dict[str, ResponseStats] = {}

    def __post_init__(self) -> None:
        if self.format != FORMAT:
            raise ValueError(f"not a {FORMAT} model (format {self.format!r})")
        n = len(self.channels)
        if n == 0 or len(set(self.channels)) != n:
            raise ValueError("channels must be a non-empty list without repeats")
        _validate("pooled", n, self.mean, self.covariance)
        check_heading(self.heading)
        known = regime_names(self.phase_edges)
        if self.phase_edges and (self.phase_edges[0] != 0.0 or sorted(self.phase_edges) != self.phase_edges):
            raise ValueError("phase_edges must start at 0 and increase")
        for name, stats in self.regimes.items():
            if name not in known:
                raise ValueError(f"unknown regime {name!r}; known: {', '.join(known)}")
            _validate(f"regime {name}", n, stats.mean, stats.covariance)

    @property
    def mu(self) -> np.ndarray:
        return np.asarray(self.mean)

    @property
    def sigma(self) -> np.ndarray:
        return np.asarray(self.covariance)

    def check(self, *, channels: Sequence[str] | None = None, frame: str | None = None,
              twin_mode: str | None = None, reanchor: str | None = None) -> None:
        """Raise ModelError naming every way this model does not fit what the caller runs."""
        wrong = []
        if channels is not None and list(channels) != self.channels:
            wrong.append(f"state vector {self.channels} (want {list(channels)})")
        if frame is not None and frame != self.frame:
            wrong.append(f"frame {self.frame!r} (want {frame!r})")
        if twin_mode is not None and twin_mode != self.twin_mode:
            wrong.append(f"twin mode {self.twin_mode!r} (want {twin_mode!r})")
        if reanchor is not None and reanchor != self.reanchor:
            wrong.append(f"re-anchoring {self.reanchor!r} (want {reanchor!r})")
        if wrong:
            raise ModelError("the normative model was made for another set-up: " + "; ".join(wrong))

    def save(self, path: str | Path) -> None:
        target = Path(path)
        target.parent.mkdir(parents=True, exist_ok=True)
        tmp = target.with_suffix(target.suffix + ".tmp")
        tmp.write_bytes(msgspec.json.format(msgspec.json.encode(self), indent=1) + b"\n")
        tmp.replace(target)


def regularise(cov: np.ndarray, *, shrinkage: float, min_std: np.ndarray) -> np.ndarray:
    """A positive-definite covariance: variances floored, correlations shrunk toward the identity.

    Working on correlations keeps the regularisation scale-free across channels in µs, rad and m/s.
    """
    std = np.sqrt(np.maximum(np.diag(cov), 0.0))
    std = np.maximum(std, min_std)
    safe = np.where(std > 0, std, 1.0)
    corr = cov / np.outer(safe, safe)
    corr = np.clip(corr, -1.0, 1.0)
    np.fill_diagonal(corr, 1.0)
    corr = (1.0 - shrinkage) * corr + shrinkage * np.eye(len(std))
    scaled: np.ndarray = corr * np.outer(std, std)
    out: np.ndarray = (scaled + scaled.T) / 2.0
    try:
        np.linalg.cholesky(out)
    except np.linalg.LinAlgError:
        raise ModelError("covariance is not positive definite even after regularisation; raise shrinkage") from None
    return out


# Floors on each channel's standard deviation: below the telemetry's own resolution a residual means
# nothing (ATTITUDE is float rad, VFR_HUD.climb float, GLOBAL_POSITION_INT in mm and cm/s, PWM in µs).
MIN_STD: dict[str, float] = {
    "roll": 1e-4, "pitch": 1e-4, "yaw": 1e-4, "roll_rate": 1e-4, "pitch_rate": 1e-4, "yaw_rate": 1e-4,
    "heading": 1e-4, "depth": 1e-3, "climb": 1e-3, "vn": 0.01, "ve": 0.01, "vd": 0.01, "groundspeed": 0.01,
    "battery_voltage": 1e-3,
}


def min_std_of(channels: Sequence[str]) -> np.ndarray:
    return np.array([MIN_STD.get(c, 1.0) for c in channels])  # servos and pilot: 1 µs


# A regime needs this many complete samples per channel to get its own statistics.
MIN_REGIME_SAMPLES_PER_CHANNEL = 50


def fit(acc: Accumulator, channels: Sequence[str], *, frame: str, twin_mode: str, reanchor: str,
        shrinkage: float = 0.01, provenance: Provenance | None = None,
        regimes: Mapping[str, Accumulator] | None = None, transient_s: float = 2.0,
        deadband_us: float = 25.0, phase_edges: Sequence[float] = (), heading: str = "integrated") -> NormativeModel:
    """The normative model from accumulated nominal residuals: pooled, and per regime where enough."""
    mean, cov = acc.moments()
    floors = min_std_of(channels)
    reg = regularise(cov, shrinkage=shrinkage, min_std=floors)
    by_regime = {}
    for name, racc in (regimes or {}).items():
        if racc.n >= MIN_REGIME_SAMPLES_PER_CHANNEL * len(channels):
            rmean, rcov = racc.moments()
            by_regime[name] = RegimeStats(mean=rmean.tolist(), covariance=regularise(
                rcov, shrinkage=shrinkage, min_std=floors).tolist(), samples=racc.n)
    prov = provenance or Provenance()
    prov.samples = acc.n
    if not prov.created:
        prov.created = dt.datetime.now(dt.UTC).isoformat(timespec="seconds")
    return NormativeModel(
        channels=list(channels), frame=frame, twin_mode=twin_mode, reanchor=reanchor,
        mean=mean.tolist(), covariance=reg.tolist(), regimes=by_regime, transient_s=transient_s,
        phase_edges=list(phase_edges), heading=heading,
        deadband_us=deadband_us, shrinkage=shrinkage,
        min_std=dict(zip(channels, floors.tolist(), strict=True)), provenance=prov,
    )  # fmt: skip


def load_model(path: str | Path) -> NormativeModel:
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise ModelError(f"cannot read the normative model {path}: {exc.strerror}") from None
    return parse_model(data, str(path))


def parse_model(data: bytes, where: str = "model") -> NormativeModel:
    try:
        return msgspec.json.decode(data, type=NormativeModel)
    except (msgspec.DecodeError, msgspec.ValidationError) as exc:
        raise ModelError(f"{where} is not a usable normative model: {exc}") from None


def widened(model: NormativeModel, factor: float) -> NormativeModel:
    """The model with every covariance scaled by `factor` (standard deviations by its square root): the spread of
    a twin against vehicles it was never fitted to, which its simulated calibration vehicles understate."""
    if not factor > 0.0:
        raise ModelError("a model is widened by a positive factor")
    regimes = {name: msgspec.structs.replace(rs, covariance=(np.asarray(rs.covariance) * factor).tolist())
               for name, rs in model.regimes.items()}
    prov = msgspec.structs.replace(model.provenance, command=f"{model.provenance.command} --widen {factor:g}".strip())
    return msgspec.structs.replace(model, covariance=(model.sigma * factor).tolist(), regimes=regimes, provenance=prov)


def without(model: NormativeModel, channels: Sequence[str]) -> NormativeModel:
    """The model on its other channels (the marginal of each Gaussian): what a detector tests when it is told
    not to trust `channels`, a twin that cannot know them on this vehicle being no alarm on them."""
    drop = set(channels)
    unknown = drop - set(model.channels)
    if unknown:
        raise ModelError(f"leave_out: channels {sorted(unknown)} are not in the model ({', '.join(model.channels)})")
    keep = [i for i, c in enumerate(model.channels) if c not in drop]
    if not keep:
        raise ModelError("leave_out would leave the model no channel")
    if len(keep) == len(model.channels):
        return model

    def sub(mean: list[float], cov: list[list[float]]) -> tuple[list[float], list[list[float]]]:
        return [mean[i] for i in keep], [[cov[i][j] for j in keep] for i in keep]

    mean, cov = sub(model.mean, model.covariance)
    regimes = {}
    for name, rs in model.regimes.items():
        rmean, rcov = sub(rs.mean, rs.covariance)
        regimes[name] = msgspec.structs.replace(rs, mean=rmean, covariance=rcov)
    return msgspec.structs.replace(
        model, channels=[model.channels[i] for i in keep], mean=mean, covariance=cov, regimes=regimes,
        min_std={c: v for c, v in model.min_std.items() if c not in drop})


def default_model_path(frame: str, commissioned: bool = False, twin_mode: str = "pilot") -> Path:
    if twin_mode == "servo":
        # For a twin driven by a real autopilot's outputs, on a vehicle not commissioned yet.
        name = f"normative_{frame}_servo.json"
    else:
        name = f"normative_{frame}_commissioned.json" if commissioned else f"normative_{frame}.json"
    return Path(str(files("aura.services.detector") / "data" / name))


def default_model(frame: str, commissioned: bool = False, twin_mode: str = "pilot") -> NormativeModel:
    """The shipped model for `frame`; `commissioned`: the one made for a twin fitted to its vehicle; `twin_mode`
    servo: the one for a twin driven by the vehicle's SERVO_OUTPUT_RAW (a real autopilot not yet commissioned)."""
    path = default_model_path(frame, commissioned, twin_mode)
    if not path.is_file():
        what, how = (" and a fitted twin", "aura calibrate --commissioned") if commissioned else ("", "aura calibrate")
        raise ModelError(f"no shipped normative model for frame {frame!r}{what} ({path}); run `{how}`")
    return load_model(path)
