"""The online detector: residual pairs in, `aura.anomaly/1` events out (the paper's Section III-B).

MD² = (r - mu)ᵀ Σ⁻¹ (r - mu) against a chi-squared threshold at the configured per-sample false-alarm
probability, with k-of-n persistence and re-arming. Missing channels are left out: the statistic is
then computed on the marginal distribution of the channels present, against the threshold for that
many degrees of freedom. mu and Σ are those of the sample's operating regime (the pilot's commands
and the phase since the twin's last re-anchor, see `regimes`), or the pooled ones when the regime is
unknown or was not calibrated. Detection is gated (disarmed, MOTOR_DETECT, settling after arming or a mode
change, at the surface, link silent, no twin partner), and each event says what was gated around it.

mu and Σ adapt by exponentially weighted estimates only while the operator has marked running as
nominal, and only with residuals that left the persistence window without raising an event; the
residuals of an event's window count as nominal only once it is marked a false alarm.
"""

import logging
import math
import secrets
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import msgspec
import numpy as np

from aura.common.channels import HORIZONTAL_SERVOS
from aura.common.schemas import (
    Anomaly,
    AnomalyTest,
    Control,
    DepthsApart,
    FieldStep,
    Gate,
    HeldVelocity,
    Telemetry,
)
from aura.services.detector.anomaly import build_anomaly
from aura.services.detector.compass import SHARES, CompassSettings, CompassTest
from aura.services.detector.config import DetectorSettings, TestName
from aura.services.detector.depths import DepthsSettings, DepthsTest, departures
from aura.services.detector.evidence import EvidenceDebouncer, chi2_evidence, evidence
from aura.services.detector.gating import Gatekeeper
from aura.services.detector.hold import HOLD_DOF, HoldChange, HoldSettings, HoldTest
from aura.services.detector.model import ModelError, NormativeModel, RegimeStats, min_std_of, regularise, without
from aura.services.detector.outputs import OutputsSettings, OutputsStep, OutputsTest
from aura.services.detector.regimes import RegimeTracker
from aura.services.detector.residuals import ResidualBuilder
from aura.services.detector.response import ResponseSettings, ResponseStep, ResponseTest

log = logging.getLogger("aura.detector")

GateReason = str
POOLED = "pooled"
_REFRESH_EVERY = 20  # adapted updates between re-inversions of Σ


# scipy.special's chi-squared functions, the ones scipy.stats.chi2 calls: importing scipy.stats takes 2-3 s of a
# restarted detector's start on a loaded 2-core machine, scipy.special a tenth of that.
def chi2_threshold(p: float, dof: int) -> float:
    from scipy.special import chdtri

    return float(chdtri(dof, p))


def chi2_sf(x: float, dof: int) -> float:
    from scipy.special import chdtrc

    return float(chdtrc(dof, x))


@dataclass
class StepResult:
    """What one pair did: its residual, its MD² (None when gated or empty) and any event raised."""

    t: float
    residual: np.ndarray | None
    md2: float | None = None
    threshold: float | None = None
    dof: int = 0
    exceed: bool = False
    gated: GateReason | None = None
    anomaly: Anomaly | None = None
    ended: str | None = None  # the id of an event that re-armed on this sample
    skipped: bool = False  # a re-anchoring twin sample: not evaluated
    hold_md2: float | None = None  # the hold test's statistic, when the sticks have been held long enough
    outputs_md2: float | None = None  # the outputs test's, likewise
    depths_md2: float | None = None  # the depths test's z², once the vehicle shows two water sensors
    compass_md2: float | None = None  # the compass test's z², under held sticks on a vehicle that sends RAW_IMU
    response_z: float | None = None  # the response test's shortfall, under one held stick (commissioned models)


class EventRecord(msgspec.Struct, kw_only=True):
    """An event the detector raised, with its residual window kept for a later false_alarm mark."""

    id: str
    onset_t: float
    detected_t: float
    end_t: float | None = None
    false_alarm: bool = False
    residuals: list[list[float]] = []  # rows of t followed by the residual vector
    regimes: list[str] = []  # the regime each row was evaluated in


class DetectorState(msgspec.Struct, kw_only=True):
    """What survives a restart: the adapted statistics and the operator's marks."""

    format: str = "aura.detector_state/1"
    channels: list[str]
    frame: str
    twin_mode: str
    reanchor: str
    model_mean: list[float]  # the model the adaptation started from, to notice a new model file
    mean: list[float]
    covariance: list[list[float]]
    regimes: dict[str, RegimeStats] = {}
    updates: int = 0
    nominal: bool = False
    t: float = 0.0
    events: list[EventRecord] = []
    # the depths test's judgment (both sensors' Pa/m and the depths spanned) once it found two water sensors
    depths_water: list[float] = []


RaisedBy = TestName
# Which test an event is put down to when several exceed at once: the first of these that does (an outputs
# event still carries the hold test's velocities as they stand, and any event the depths test's reading).
PRECEDENCE: tuple[RaisedBy, ...] = ("residual", "hold", "outputs", "depths", "compass", "response")


def raised_by(exceeding: dict[RaisedBy, bool]) -> RaisedBy:
    return next(test for test in PRECEDENCE if exceeding[test])


@dataclass
class _Deferred:
    """A triggered event held back until the pilot's channels as of its onset are known."""

    onset: float
    real: Telemetry
    twin: Telemetry
    r: np.ndarray
    m2: float
    th: float
    dof: int
    by: RaisedBy
    held: HoldChange | None
    stepped: OutputsStep | None
    apart: DepthsApart | None
    field: FieldStep | None
    answered: ResponseStep | None


@dataclass
class _Gating:
    reason: GateReason | None = None
    since: float = 0.0
    history: deque[Gate] = field(default_factory=lambda: deque(maxlen=32))


class Stats:
    """One mean and covariance (pooled or of one regime), with the inverses MD² needs."""

    def __init__(self, mu: np.ndarray, sigma: np.ndarray, floors: np.ndarray) -> None:
        self.origin = (mu.copy(), sigma.copy())
        self.mu = mu.copy()
        self.sigma = sigma.copy()
        self.floors = floors
        self.dim = len(mu)
        self._inverses: dict[bytes, np.ndarray] = {}
        self._since_refresh = 0
        self.refresh()

    def refresh(self) -> None:
        self.precision = np.linalg.inv(self.sigma)
        self._inverses.clear()

    def sub_precision(self, present: np.ndarray) -> np.ndarray:
        key = present.tobytes()
        cached = self._inverses.get(key)
        if cached is None:
            idx = np.flatnonzero(present)
            cached = self._inverses[key] = np.linalg.inv(self.sigma[np.ix_(idx, idx)])
        return cached

    def md2(self, r: np.ndarray) -> tuple[float, int]:
        d = r - self.mu
        present = ~np.isnan(d)
        if present.all():
            return float(d @ self.precision @ d), self.dim
        n = int(present.sum())
        if n == 0:
            return math.nan, 0
        dp = d[present]
        return float(dp @ self.sub_precision(present) @ dp), n

    def parts(self, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(indices present, d_i (Σ⁻¹ d)_i): each channel's part of MD²."""
        d = r - self.mu
        present = ~np.isnan(d)
        idx = np.flatnonzero(present)
        prec = self.precision if present.all() else self.sub_precision(present)
        dp = d[idx]
        return idx, dp * (prec @ dp)

    def adapt(self, r: np.ndarray, alpha: float) -> None:
        """The paper's exponentially weighted update: mu first, then Σ about the new mu."""
        mu = (1.0 - alpha) * self.mu + alpha * r
        d = r - mu
        self.mu = mu
        self.sigma = (1.0 - alpha) * self.sigma + alpha * np.outer(d, d)
        self._since_refresh += 1
        if self._since_refresh >= _REFRESH_EVERY:
            self.settle()

    def settle(self) -> None:
        self._since_refresh = 0
        if (np.diag(self.sigma) < self.floors**2).any():
            # Residuals calmer than the telemetry's resolution must not make the detector hair-triggered.
            self.sigma = regularise(self.sigma, shrinkage=0.0, min_std=self.floors)
        try:
            self.refresh()
        except np.linalg.LinAlgError:
            log.warning("the adapted covariance became singular: going back to the model's")
            self.mu, self.sigma = self.origin[0].copy(), self.origin[1].copy()
            self.refresh()


class Detector:
    def __init__(
        self,
        model: NormativeModel,
        settings: DetectorSettings | None = None,
        *,
        vehicle: str = "rov1",
        new_id: Callable[[float], str] | None = None,
    ) -> None:
        self.settings = s = settings or DetectorSettings()
        model.check(frame=s.frame, twin_mode=s.twin_mode, reanchor=s.reanchor)
        model = without(model, s.leave_out)
        self.model = model
        self.vehicle = vehicle
        self.channels = tuple(model.channels)
        self.builder = ResidualBuilder(self.channels, s.max_age_s, heading=model.heading)
        self._floors = min_std_of(self.channels)
        self._new_id = new_id or _random_id(vehicle)
        self.stats: dict[str, Stats] = {POOLED: Stats(model.mu, model.sigma, self._floors)}
        for name, rs in model.regimes.items():
            self.stats[name] = Stats(np.asarray(rs.mean), np.asarray(rs.covariance), self._floors)
        self.regimes = RegimeTracker(transient_s=model.transient_s, deadband_us=model.deadband_us,
                                     max_age_s=s.max_age_s, phase_edges=model.phase_edges,
                                     max_stick_gap_s=s.max_stick_gap_s, unseen_sticks_s=s.unseen_sticks_s)
        self.regime = POOLED
        self._thresholds: dict[int, float] = {}
        self.dim = len(self.channels)
        self.threshold = self.threshold_for(self.dim)
        self.debounce = EvidenceDebouncer(s.persistence_k, s.persistence_n, s.rearm_s,
                                          min(s.evidence_min, s.persistence_k))
        self.hold = HoldTest(HoldSettings(sigma=s.hold_sigma), s.max_age_s) if s.hold else None
        self.hold_threshold = self.threshold_for(HOLD_DOF)
        self.outputs = OutputsTest(model.frame, OutputsSettings(), s.max_age_s) \
            if s.outputs else None
        self.outputs_threshold = s.outputs_threshold**2
        self.depths = DepthsTest(DepthsSettings(surface_depth=s.surface_depth), s.max_age_s) if s.depths else None
        self.depths_threshold = s.depths_threshold**2
        self.compass = CompassTest(CompassSettings(threshold=s.compass_threshold), s.max_age_s) if s.compass else None
        self.compass_threshold = s.compass_threshold**2
        self.response = ResponseTest(model.responses, self.channels, ResponseSettings(deadband_us=model.deadband_us),
                                     s.max_age_s) if s.response and model.responses else None
        self.nominal = False
        self.updates = 0
        self._pending: deque[tuple[float, str, np.ndarray]] = deque()
        self._gating = _Gating()
        self.gatekeeper = Gatekeeper(s)
        self._trace: deque[tuple[float, float]] = deque()
        self._window: deque[tuple[Telemetry, Telemetry]] = deque()
        self.events: dict[str, EventRecord] = {}
        self.active: EventRecord | None = None
        # An event whose onset came after the last pilot's channels seen: raised once they show the sticks
        # did not move meanwhile (a stick the twin had not seen yet gates it instead).
        self._deferred: _Deferred | None = None
        self._seq = 0
        self._last_t = -math.inf
        self._last_saved_t = -math.inf
        self.dirty = False

    # --- statistics ------------------------------------------------------------------------------

    def threshold_for(self, dof: int) -> float:
        th = self._thresholds.get(dof)
        if th is None:
            th = self._thresholds[dof] = chi2_threshold(self.settings.false_alarm_probability, dof)
        return th

    @property
    def mu(self) -> np.ndarray:
        """The pooled mean (each regime has its own in `stats`)."""
        return self.stats[POOLED].mu

    @property
    def sigma(self) -> np.ndarray:
        return self.stats[POOLED].sigma

    def md2(self, r: np.ndarray, regime: str = POOLED) -> tuple[float, int]:
        """MD² of a residual vector on the channels present, and its degrees of freedom."""
        return self.stats.get(regime, self.stats[POOLED]).md2(r)

    def contributions(self, r: np.ndarray, regime: str = POOLED) -> dict[str, float]:
        """Each channel's share of MD²: d_i (Σ⁻¹ d)_i, negatives clipped, normalised to sum to 1."""
        if np.isnan(r).all():
            return {}
        idx, parts = self.stats.get(regime, self.stats[POOLED]).parts(r)
        parts = np.maximum(parts, 0.0)
        total = float(parts.sum())
        if total <= 0.0 or not math.isfinite(total):
            return {}
        return {self.channels[i]: float(p / total) for i, p in zip(idx, parts, strict=True)}

    # --- gating ----------------------------------------------------------------------------------

    def _set_gate(self, reason: GateReason | None, t: float) -> None:
        g = self._gating
        if reason == g.reason:
            return
        if g.reason is not None:
            g.history.append(Gate(reason=g.reason, since=g.since, until=t))  # type: ignore[arg-type]
        g.reason = reason
        g.since = t
        if reason is not None:
            # An event never straddles a gate, and nothing inside one is learnt.
            self.debounce.clear()
            self._pending.clear()
            if self._deferred is not None:
                self._deferred = None
                self.debounce.end()

    def gates_since(self, t0: float) -> list[Gate]:
        g = self._gating
        out = [gate for gate in g.history if gate.until is None or gate.until >= t0]
        if g.reason is not None:
            out.append(Gate(reason=g.reason, since=g.since))  # type: ignore[arg-type]
        return out

    def no_partner(self, real: Telemetry) -> None:
        """A real sample whose twin never came: detection is held off over it."""
        g = self._gating
        if g.reason is not None:
            return
        last = g.history[-1] if g.history else None
        if last is not None and last.reason == "no_partner" and last.until is not None and real.t - last.until <= 1.0:
            last.until = max(last.until, real.t)  # one stretch, not one entry per sample
        else:
            g.history.append(Gate(reason="no_partner", since=real.t, until=real.t))

    # --- the step --------------------------------------------------------------------------------

    def step(self, real: Telemetry, twin: Telemetry) -> StepResult:
        s = self.settings
        t = real.t
        if t < self._last_t - 5.0:
            self._restart_clock(t)
        self._last_t = t
        regime = self.regimes.regime(real, twin) or POOLED
        reason = self.gatekeeper.reason(real)
        if reason is None and self.regimes.sticks_unseen(t):
            reason = "sticks_unseen"
        self._set_gate(reason, t)
        self._remember(t, real, twin)
        r = self.builder.build(real, twin)  # also keeps the twin's history for age alignment
        apart = self.depths.update(real) if self.depths is not None else None  # the water column knows no gate
        if regime not in self.stats:
            regime = POOLED
        self.regime = regime
        if reason is not None:
            if self.hold is not None:
                self.hold.reset()
            if self.outputs is not None:
                self.outputs.reset()
            if self.response is not None:
                self.response.reset()
            if self.compass is not None:
                self.compass.reset()
            return StepResult(t, None, gated=reason)
        held = self.hold.update(real, self.regimes.held_since) if self.hold is not None else None
        stepped = self.outputs.update(real) if self.outputs is not None else None
        field = self.compass.update(real, self.regimes.held_since) if self.compass is not None else None
        if twin.reanchored:
            # The twin adopted the real state on this sample: its state residual is zero by construction.
            if self.response is not None:
                self.response.reanchored(t)
            return StepResult(t, None, skipped=True)
        answered = self.response.update(real, twin, r, self.regimes.held_since) if self.response is not None else None
        m2, dof = self.stats[regime].md2(r)
        if dof == 0:
            return StepResult(t, r)
        th = self._thresholds.get(dof) or self.threshold_for(dof)
        exceeding: dict[RaisedBy, bool] = {
            "residual": m2 > th,
            "hold": held is not None and held.md2 > self.hold_threshold,
            "outputs": stepped is not None and stepped.md2 > self.outputs_threshold,
            "depths": apart is not None and apart.z**2 > self.depths_threshold,
            "compass": field is not None and field.z**2 > self.compass_threshold,
            "response": answered is not None and answered.z > self.settings.response_threshold,
        }
        self._trace.append((t, m2))
        alarm = any(exceeding.values())
        result = StepResult(t, r, m2, th, dof, alarm, hold_md2=held.md2 if held else None,
                            outputs_md2=stepped.md2 if stepped else None,
                            depths_md2=apart.z**2 if apart is not None else None,
                            compass_md2=field.z**2 if field is not None else None,
                            response_z=answered.z if answered is not None else None)
        # each test's statistic over its threshold on the MD² scale: the sample's evidence (the response test one-sided)
        ratios: dict[RaisedBy, float | None] = {
            "residual": chi2_evidence(m2, dof, s.false_alarm_probability) if "residual" in s.evidence else None,
            "hold": held.md2 / self.hold_threshold if held else None,
            "outputs": stepped.md2 / self.outputs_threshold if stepped else None,
            "depths": apart.z**2 / self.depths_threshold if apart is not None else None,
            "compass": field.z**2 / self.compass_threshold if field is not None else None,
            "response": (max(answered.z, 0.0) / s.response_threshold) ** 2 if answered is not None else None,
        }
        weight = evidence((ratios[test] for test in s.evidence), s.persistence_k) if s.evidence else None
        was_active = self.debounce.active
        trigger = self.debounce.update(t, alarm, weight)
        if trigger is not None:
            by = raised_by(exceeding)
            self._deferred = _Deferred(trigger.onset_t, real, twin, r, m2, th, dof, by, held, stepped, apart, field,
                                       answered)
        if self._deferred is not None and not self.regimes.sticks_pending(self._deferred.onset):
            d, self._deferred = self._deferred, None
            result.anomaly = self._raise(d.onset, t, d.real, d.twin, r=d.r, m2=d.m2, th=d.th, dof=d.dof, by=d.by,
                                         held=d.held, stepped=d.stepped, apart=d.apart, field=d.field,
                                         answered=d.answered)
        elif trigger is None and was_active and not self.debounce.active and self.active is not None:
            self.active.end_t = t
            result.ended = self.active.id
            self.active = None
        if self.active is not None:
            self._keep_event_residual(self.active, t, regime, r)
            if self.active.false_alarm and self.nominal:
                self._adapt(regime, r)
        else:
            self._queue_nominal(t, regime, r)
        if self.dirty and s.state_file and t - self._last_saved_t >= s.save_every_s:
            self.save_state(s.state_file)
        return result

    def _restart_clock(self, t: float) -> None:
        log.warning("vehicle time went back to %.2f s (a reboot?): starting the windows afresh", t)
        self.debounce.end()
        self._pending.clear()
        self._trace.clear()
        self._window.clear()
        self.gatekeeper.restart()
        self.regimes.restart()
        if self.hold is not None:
            self.hold.reset()
        if self.outputs is not None:
            self.outputs.reset()
        if self.depths is not None:
            self.depths.restart()
        if self.response is not None:
            self.response.reset()
        self._last_saved_t = -math.inf
        if self.active is not None:
            self.active.end_t = self._last_t
            self.active = None

    def _remember(self, t: float, real: Telemetry, twin: Telemetry) -> None:
        s = self.settings
        self._window.append((real, twin))
        horizon = t - max(s.window_before_s, s.trace_s) - s.persistence_n * 0.5
        while self._window and self._window[0][0].t < horizon:
            self._window.popleft()
        while self._trace and self._trace[0][0] < t - s.trace_s:
            self._trace.popleft()

    def _raise(self, onset: float, t: float, real: Telemetry, twin: Telemetry, *, r: np.ndarray,
               m2: float, th: float, dof: int, by: RaisedBy = "residual", held: HoldChange | None = None,
               stepped: OutputsStep | None = None, apart: DepthsApart | None = None, field: FieldStep | None = None,
               answered: ResponseStep | None = None) -> Anomaly:
        """The event's payload: the statistic of the test it is put down to (`by`); the depths and compass tests'
        readings on any event that has them."""
        s = self.settings
        self._seq += 1
        event = EventRecord(id=self._new_id(t), onset_t=onset, detected_t=t)
        # The residuals from onset on were waiting in the adaptation queue: they belong to the event.
        for tp, gp, rp in self._pending:
            if tp >= onset:
                self._keep_event_residual(event, tp, gp, rp)
        self._pending = deque(item for item in self._pending if item[0] < onset)
        self.events[event.id] = event
        while len(self.events) > s.keep_events:
            self.events.pop(next(iter(self.events)))
        self.active = event
        self.dirty = True
        window = [(a, b) for a, b in self._window if a.t >= onset - s.window_before_s]
        test: AnomalyTest = "residual"  # a response event is a residual event on the held axis
        if by == "depths" and apart is not None:
            m2, th, dof, contributions, payload = apart.z**2, self.depths_threshold, 1, departures(apart), None
            test = "depths"
        elif by == "compass" and field is not None:
            m2, th, dof, contributions, payload = field.z**2, self.compass_threshold, 1, dict(SHARES), None
            test = "compass"
        elif by == "response" and answered is not None:
            # the residual on the held axis alone: a residual event, its statistic the axis's shortfall
            m2, th, dof, contributions = answered.z**2, self.settings.response_threshold**2, 1, answered.contributions()
            payload = None
        elif by == "outputs" and stepped is not None:
            m2, th, dof, contributions = stepped.md2, self.outputs_threshold, len(stepped.now), stepped.contributions()
            test = "outputs"
            # The horizontal outputs' step as the outputs test reckoned it, beside the velocities that stayed.
            payload = None if held is None else HeldVelocity(
                surge_before=held.before[0], sway_before=held.before[1], surge_now=held.now[0], sway_now=held.now[1],
                outputs_before={k: stepped.before[k] for k in HORIZONTAL_SERVOS},
                outputs_now={k: stepped.now[k] for k in HORIZONTAL_SERVOS},
                outputs_spread={k: stepped.spread[k] for k in HORIZONTAL_SERVOS})
        elif by != "hold" or held is None:
            contributions, payload = self.contributions(r, self.regime), None
        else:
            m2, th, dof, contributions = held.md2, self.hold_threshold, HOLD_DOF, held.contributions()
            before, now = self.hold.outputs() if self.hold is not None else ({}, {})
            spread = self.hold.spread() if self.hold is not None else {}
            payload = HeldVelocity(surge_before=held.before[0], sway_before=held.before[1],
                                   surge_now=held.now[0], sway_now=held.now[1], outputs_before=before, outputs_now=now,
                                   outputs_spread=spread)
            test = "hold"
        return build_anomaly(
            event_id=event.id, vehicle=self.vehicle, seq=self._seq, onset_t=onset, detected_t=t,
            md2=m2, threshold=th, dof=dof, p_value=chi2_sf(m2, dof), contributions=contributions,
            real=real, twin=twin, frame=self.model.frame, gated=self.gates_since(onset - s.trace_s),
            trace=list(self._trace), window=window, max_window=s.max_window, share=s.signature_share, held=payload,
            current_scale=s.current_scale if s.draw else None, depths=apart, field=field, test=test,
        )  # fmt: skip

    def _keep_event_residual(self, event: EventRecord, t: float, regime: str, r: np.ndarray) -> None:
        if len(event.residuals) < self.settings.keep_event_samples:
            event.residuals.append([t, *r.tolist()])
            event.regimes.append(regime)

    # --- adaptation ------------------------------------------------------------------------------

    def _queue_nominal(self, t: float, regime: str, r: np.ndarray) -> None:
        """Hold a residual until it has left the persistence window without raising an event."""
        if not self.nominal:
            return
        self._pending.append((t, regime, r))
        while len(self._pending) > self.settings.persistence_n:
            _, old_regime, old = self._pending.popleft()
            self._adapt(old_regime, old)

    def _adapt(self, regime: str, r: np.ndarray) -> None:
        if not np.isfinite(r).all():
            return  # only complete residual vectors are learnt from
        stats = self.stats.get(regime, self.stats[POOLED])
        stats.adapt(r, self.settings.alpha)
        self.updates += 1
        self.dirty = True

    def control(self, message: Control) -> str:
        """Apply an operator or agent mark; returns what was done, for the log."""
        if message.command == "nominal":
            self.nominal = bool(message.nominal)
            self._pending.clear()
            self.dirty = True
            return f"nominal running {'on: adapting' if self.nominal else 'off: not adapting'} (by {message.by})"
        event = self.events.get(message.anomaly_id or "")
        if event is None:
            raise KeyError(f"false_alarm for unknown event {message.anomaly_id!r}: nothing adapted")
        if event.false_alarm:
            return f"event {event.id} was already marked a false alarm"
        event.false_alarm = True
        used = 0
        regimes = event.regimes if len(event.regimes) == len(event.residuals) else [POOLED] * len(event.residuals)
        for row, regime in zip(event.residuals, regimes, strict=True):
            r = np.asarray(row[1:])
            if np.isfinite(r).all():
                self._adapt(regime, r)
                used += 1
        for stats in self.stats.values():
            stats.settle()
        self.dirty = True
        return f"event {event.id} marked a false alarm by {message.by}: its window ({used} samples) learnt as nominal"

    # --- persistence across restarts -------------------------------------------------------------

    def state(self) -> DetectorState:
        m = self.model
        pooled = self.stats[POOLED]
        return DetectorState(
            channels=list(self.channels), frame=m.frame, twin_mode=m.twin_mode, reanchor=m.reanchor,
            model_mean=list(m.mean), mean=pooled.mu.tolist(), covariance=pooled.sigma.tolist(),
            regimes={name: RegimeStats(mean=st.mu.tolist(), covariance=st.sigma.tolist())
                     for name, st in self.stats.items() if name != POOLED},
            updates=self.updates, nominal=self.nominal, t=self._last_t if math.isfinite(self._last_t) else 0.0,
            events=list(self.events.values()),
            depths_water=list(self.depths.water) if self.depths is not None and self.depths.water else [],
        )  # fmt: skip

    def save_state(self, path: str | Path) -> None:
        target = Path(path)
        target.parent.mkdir(parents=True, exist_ok=True)
        tmp = target.with_suffix(target.suffix + ".tmp")
        tmp.write_bytes(msgspec.json.encode(self.state()))
        tmp.replace(target)
        self.dirty = False
        self._last_saved_t = self._last_t

    def restore(self, state: DetectorState) -> None:
        m = self.model
        if (state.channels, state.frame, state.twin_mode, state.reanchor) != (
            m.channels, m.frame, m.twin_mode, m.reanchor
        ):
            raise ModelError("the saved detector state belongs to another state vector, frame or twin set-up")
        if not np.allclose(state.model_mean, m.mean):
            raise ModelError("the saved detector state was adapted from another normative model")
        if set(state.regimes) != set(self.stats) - {POOLED}:
            raise ModelError("the saved detector state has other regimes than the normative model")
        restored = {}
        for name, (mean, cov) in {POOLED: (state.mean, state.covariance),
                                  **{k: (v.mean, v.covariance) for k, v in state.regimes.items()}}.items():
            mu, sigma = np.asarray(mean), np.asarray(cov)
            if mu.shape != (self.dim,) or sigma.shape != (self.dim, self.dim) or not (
                np.isfinite(mu).all() and np.isfinite(sigma).all()
            ):
                raise ModelError("the saved detector state is malformed")
            try:
                np.linalg.cholesky(sigma)
            except np.linalg.LinAlgError:
                raise ModelError("the saved detector state has a covariance that is not positive definite") from None
            restored[name] = (mu, sigma)
        for name, (mu, sigma) in restored.items():
            self.stats[name].mu, self.stats[name].sigma = mu, sigma
            self.stats[name].refresh()
        self.updates = state.updates
        self.nominal = state.nominal
        self.events = {e.id: e for e in state.events}
        if self.depths is not None and len(state.depths_water) == 3 and all(map(math.isfinite, state.depths_water)):
            first, second, span = state.depths_water
            self.depths.water = (first, second, span)  # a detector restarted at a held depth need not see a dive again
        self.dirty = False

    def load_state(self, path: str | Path) -> bool:
        """Restore the adapted state from `path` if it is there and fits; False (and a log line) if not."""
        p = Path(path)
        if not p.is_file():
            return False
        try:
            state = msgspec.json.decode(p.read_bytes(), type=DetectorState)
            self.restore(state)
        except (msgspec.DecodeError, msgspec.ValidationError, ModelError) as exc:
            log.warning("ignored the saved detector state %s (%s): starting from the model", p, exc)
            return False
        log.info("restored the adapted detector state from %s (%d updates)", p, self.updates)
        return True


def _random_id(vehicle: str) -> Callable[[float], str]:
    boot = secrets.token_hex(3)
    counter = iter(range(1, 1 << 62))

    def new_id(t: float) -> str:
        return f"{vehicle}-{boot}-{next(counter)}-{int(t * 1000)}"

    return new_id
