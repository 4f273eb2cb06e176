"""`aura commission LOG...`: one vehicle profile from nominal logs a team vouches for.

1. The twin is driven by the vehicle's own SERVO_OUTPUT_RAW (`[twin] input = "servo"`): a real autopilot's
   controller is not AURA's ArduSub-like one, and on ArduSub SITL recordings the pilot-driven twin raised
   three times the false alarms (EVALUATION.md, "A vehicle no one here wrote"). Its damping per axis, thrust
   and buoyancy are fitted to the first part of each log (`aura twin fit`'s least squares), each with its
   standard error; a knob at its bound or ill-determined is said in the report.
2. The detector's model is made from the logs' own residuals against that twin, per regime, on the same part.
3. Both are checked on the held-out rest of each log: the detector's events and share of samples over the
   threshold there.
4. The battery current sensor's offset and scale against the T200 table's draw are fitted where the logs
   vary the draw enough; else the profile has none and the draw cues stay out.
5. The manoeuvres seen (minutes of each, armed and submerged) and those still needed.
"""

import datetime as dt
import math
import sys
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any

import typer

from aura.commission_model import ModelPolicy
from aura.common.cli import ConfigOption, LogLevelOption

# The knobs a servo-driven twin needs from a real vehicle: per-axis damping (speeds and rates at given outputs),
# thrust, buoyancy (the climb at idle outputs). Roll and pitch damping and the added mass are barely told by
# 10 Hz telemetry of a self-righting vehicle, so they stay as published.
KNOBS = ("damping_surge", "damping_sway", "damping_heave", "damping_yaw", "thrust", "buoyancy")
HOLDOUT = 0.3  # the last share of each log's time, kept for the check
FIT_SECONDS = 120.0  # at most this much of each log's fitting part enters the twin fit (spread over it)
FIT_WINDOW_S = 10.0
MAX_EVALUATIONS = 40
# What a bench may reuse of a kept profile: its twin fit always; the rest only if made by this commissioning.
# 4: each log held out of a model of the others (aura.crosscheck), said in the profile; 5: the model floored by it;
# 6: the response test's statistics in the model; 7: the model bounded by its effective sample counts, 8: and
# its thin regimes
PROFILE_VERSION = 8
WIDENING = (2.0, 4.0, 8.0, 16.0, 32.0)  # the model's variance scaled, in turn, while the held-out part raises events
# ... or while more than this share of its samples pass the threshold (at a per-sample false-alarm probability of
# 1e-8, a share this high says the model's tails are too thin, even where persistence raised nothing).
MAX_EXCEED_SHARE = 1e-3
# How the model is made from the logs' residual sums (aura.commission_model): each regime at least as wide as the
# logs held out of a model of the others show, and at least as the held-out widening. On development vehicles
# (seed 1007) it took the false alarms from 12.9 to 7.6 per hour at 33 of 45 faults detected against 36, and left
# the SITL recordings' figures as they were (EVALUATION.md, "Commissioned models that know how little they saw").
# Widened only in the regimes or channels whose held-out part asked, the same logs (10 min per profile) raised 8-13
# false alarms in 1.87 h where this raised 1, for 0-3 of 45 detections more ("A commissioned model widened where
# its held-out part asks"). Each regime's channels are then at least as wide as the 95% upper bound of their variance
# on the samples they are worth (aura.effective_n): on ArduSub SITL a dive held out of commissioning raised 4 false
# alarms on a model whose strafes' ve was worth 14 samples, and none with it ("A commissioned model honest about
# how much it saw"); a regime too thin for statistics of its own gets the pooled ones, bounded by its own samples
# (the last held-out false alarm there, in a transient regime, went with it).
POLICY = ModelPolicy(fold_floor=True, fold_after_widening=True, effective=True, thin=True)


def quiet(samples: int, exceed: int, events: int, share: float = MAX_EXCEED_SHARE) -> bool:
    """What a model must do on nominal running held out of it: raise no event, and few samples over the threshold."""
    return events == 0 and exceed <= share * samples


# Manoeuvres a commissioning should see, with the minutes each needs before the profile says it is covered: what
# 10 min of each simulated pilot profile flies, where development vehicles' held-out nominal running raised 0.32
# false alarms per hour (2 min per profile, a fifth of these: 7.6; EVALUATION.md, "Commissioned models that know
# how little they saw"). Strafe is not measured alone and takes forward/reverse's: on ArduSub SITL a model whose
# logs held 50 s of strafes raised four false alarms in a held-out dive's 97 s of them.
NEEDED_MIN = {"hover": 20.0, "forward/reverse": 10.0, "strafe": 10.0, "yaw turn": 7.0, "descent": 4.0, "climb": 4.0}
STICK_US = 25.0  # a stick further off neutral than this is commanded
# The current sensor is fitted only where the table's draw varied at least this much (A, standard deviation).
MIN_DRAW_SPREAD_A = 0.5
MIN_CURRENT_SAMPLES = 100


def manoeuvre(real: Any) -> str | None:
    """What the pilot is flying in this sample, by its sticks: None before arming or without them."""
    if not real.armed:
        return None
    values = real.values
    sticks = {}
    for name in ("pilot_throttle", "pilot_yaw", "pilot_forward", "pilot_lateral"):
        reading = values.get(name)
        if reading is None:
            return None
        sticks[name] = reading.value - 1500.0
    vertical = sticks["pilot_throttle"]
    if abs(sticks["pilot_yaw"]) > STICK_US:
        return "yaw turn"
    if abs(sticks["pilot_forward"]) > STICK_US:
        return "forward/reverse"
    if abs(sticks["pilot_lateral"]) > STICK_US:
        return "strafe"
    if vertical < -STICK_US:
        return "descent"
    if vertical > STICK_US:
        return "climb"
    return "hover"


def coverage(pairs: Sequence[tuple[Any, Any]]) -> dict[str, float]:
    """Minutes of each manoeuvre over the samples (at the telemetry's rate)."""
    counts: Counter[str] = Counter()
    last_t = None
    for real, _ in pairs:
        what = manoeuvre(real)
        if what is not None and last_t is not None and 0.0 < real.t - last_t < 1.0:
            counts[what] += real.t - last_t
        last_t = real.t
    return {k: round(v / 60.0, 2) for k, v in sorted(counts.items())}


def short_of(seen: Mapping[str, float]) -> dict[str, float]:
    """The manoeuvres seen for fewer minutes than NEEDED_MIN asks, with the minutes each still lacks."""
    return {what: need - seen.get(what, 0.0) for what, need in NEEDED_MIN.items() if seen.get(what, 0.0) < need}


def still_needed(seen: Mapping[str, float]) -> list[str]:
    return [f"fly {math.ceil(10.0 * more) / 10.0:.1f} more minutes of {what}" for what, more in short_of(seen).items()]


def current_sensor(pairs: Sequence[tuple[Any, Any]], frame: str) -> Any:
    """reported = offset + scale * table, by least squares over samples with fresh current, voltage and outputs;
    None when the logs do not vary the draw enough to tell the scale from the offset."""
    import numpy as np

    from aura.common.channels import FRAME_THRUSTERS, SERVO_CHANNELS
    from aura.common.profile import CurrentSensor
    from aura.common.thruster import draw
    from aura.services.detector.anomaly import DRAW_MAX_AGE_S

    outputs = SERVO_CHANNELS[:FRAME_THRUSTERS[frame]]
    rows = []
    for real, _ in pairs:
        fresh = [r.value for name in ("battery_current", "battery_voltage", *outputs)
                 if (r := real.values.get(name)) is not None and r.age <= DRAW_MAX_AGE_S and math.isfinite(r.value)]
        if len(fresh) == len(outputs) + 2 and real.armed:
            current, voltage, *pwm = fresh
            rows.append((draw(pwm, voltage), current))
    if len(rows) < MIN_CURRENT_SAMPLES:
        return None
    table, reported = np.asarray(rows).T
    if float(np.std(table)) < MIN_DRAW_SPREAD_A:
        return None
    scale, offset = np.polyfit(table, reported, 1)
    rms = float(np.sqrt(np.mean(np.square(reported - (offset + scale * table)))))
    return CurrentSensor(offset_a=round(float(offset), 3), scale=round(float(scale), 4), rms_a=round(rms, 3),
                         samples=len(rows))


def _windows(samples: Sequence[Any], seconds: float, window: float = FIT_WINDOW_S) -> list[Any]:
    """At most `seconds` of the samples, in windows spread evenly over them (the fit re-anchors at each gap)."""
    if not samples:
        return []
    span = samples[-1].t - samples[0].t
    if span <= seconds:
        return list(samples)
    stride = span / max(1, math.floor(seconds / window))
    t0 = samples[0].t
    return [s for s in samples if ((s.t - t0) % stride) < window]


@dataclass
class Commissioned:
    """What `commission` made, before it is written."""

    params: Any  # VehicleParams
    model: Any  # NormativeModel
    profile: Any  # VehicleProfile
    report: Any  # the twin's FitReport
    lines: list[str] = field(default_factory=list)


def commission(logs: Sequence[Path], name: str, *, frame: str | None = None, params: str | None = None,
               fit_seconds: float = FIT_SECONDS, max_evaluations: int = MAX_EVALUATIONS,
               holdout: float = HOLDOUT, command: str = "", reuse: Any = None,
               model_policy: Any = None, replayed: list[Any] | None = None) -> Commissioned:
    """Identify the twin, build the detector's model, check both on the held-out part, as one profile.

    `reuse`: a profile already made from the same logs (`common.profile.Loaded`) whose fitted twin is taken as it
    is, with its fit report; the residual model and the checks are made again. `model_policy`: an
    `aura.commission_model.ModelPolicy` for the model (None: `POLICY`). `replayed`: the logs' pairs against this
    twin from an earlier call with the same `reuse` (a bench remaking the model under several policies); an empty
    list is filled."""
    import msgspec

    from aura.calibrate import DEADBAND_US, HEADING, PHASE_EDGES, TRANSIENT_S, _version
    from aura.common.profile import FitSummary, Knob, Provenance, VehicleProfile
    from aura.common.vehicle import load_params
    from aura.crosscheck import accumulate, cross_check, merged
    from aura.pipeline import replay
    from aura.services.detector.config import DetectorSettings
    from aura.services.detector.detector import POOLED, Detector
    from aura.services.detector.model import Accumulator, widened
    from aura.services.detector.model import Provenance as ModelProvenance
    from aura.services.detector.model import fit as fit_model
    from aura.services.detector.residuals import default_channels
    from aura.services.twin.config import TwinSettings
    from aura.services.twin.core import Twin
    from aura.services.twin.fit import KNOBS as ALL_KNOBS
    from aura.services.twin.fit import fit
    from aura.services.twin.tlog import read_tlog

    if not logs:
        raise ValueError("give at least one nominal log")
    read = [read_tlog(str(p)) for p in logs]
    seen_frame = next((s.frame for log in read for s in log.samples if s.frame), None)
    frame = frame or seen_frame or "vectored"
    if seen_frame is not None and seen_frame != frame:
        raise ValueError(f"the logs are of frame {seen_frame}, not {frame}")
    from aura.calibrate import _params_for

    base_name = params or _params_for(frame)
    start = load_params(base_name)
    if start.frame != frame:
        raise ValueError(f"parameter set {base_name} is frame {start.frame}, not {frame}")
    twin_overrides: dict[str, Any] = {"input": "servo"}
    settings = msgspec.convert(twin_overrides, TwinSettings)
    cut = [(log.samples[-1].t - holdout * (log.samples[-1].t - log.samples[0].t)) if log.samples else math.inf
           for log in read]
    fit_part = [_windows([s for s in log.samples if s.t < c], fit_seconds) for log, c in zip(read, cut, strict=True)]
    if not any(fit_part):
        raise ValueError("no usable samples in the logs (are they empty, or of another vehicle?)")
    if reuse is None:
        report = fit([p for p in fit_part if p], start, settings=settings, knobs=KNOBS,
                     max_evaluations=max_evaluations)
        fitted = report.params
    else:
        report = _reused_report(reuse)
        fitted = report.params
    policy = Twin(fitted, settings).policy
    channels = default_channels(frame, settings.input)
    with _Quiet():
        pairs = list(replayed or [])
        for path in logs[len(pairs):]:
            pairs.append(list(replay(str(path), params=_save_tmp(fitted), twin=twin_overrides)))
    if replayed is not None and not replayed:
        replayed.extend(pairs)
    # Vehicle time of each log's cut: the Assembler's t and ATTITUDE.time_boot_ms are the same clock.
    train = [[(a, b) for a, b in p if a.t < c] for p, c in zip(pairs, cut, strict=True)]
    held = [[(a, b) for a, b in p if a.t >= c] for p, c in zip(pairs, cut, strict=True)]
    per_log = [accumulate(part, channels, HEADING) for part in train]
    accs: dict[str, Accumulator] = merged(per_log)
    pooled = accs.pop(POOLED)
    if pooled.n < 10 * len(channels):
        raise ValueError(f"only {pooled.n} usable residual samples in the logs: too few to model the residuals "
                         "(were they armed and submerged?)")
    chosen = POLICY if model_policy is None else model_policy
    made_as = command if chosen == ModelPolicy() else f"{command} (model: {chosen.name})".strip()
    prov = ModelProvenance(source="logs", command=made_as, logs=[str(p) for p in logs], rate_hz=10.0,
                           vehicles=f"{name}: twin {base_name} fitted ({', '.join(KNOBS)}), driven by SERVO_OUTPUT_RAW",
                           aura_version=_version())
    def make_model(sums: dict[str, Accumulator]) -> Any:
        rest = dict(sums)
        return fit_model(rest.pop(POOLED), channels, frame=frame, twin_mode=settings.input, reanchor=policy,
                         provenance=prov, regimes=rest, transient_s=TRANSIENT_S, deadband_us=DEADBAND_US,
                         phase_edges=PHASE_EDGES, heading=HEADING)

    model = make_model({POOLED: pooled, **accs})
    ratios: dict[str, float] = {}
    if chosen.prior_samples > 0 or chosen.fold_floor:
        from aura.commission_model import apply, fold_inflation
        from aura.services.detector.model import default_model

        ratios = fold_inflation(per_log, make_model) if chosen.fold_floor else {}
        model = apply(chosen, model, prior=default_model(frame, twin_mode=settings.input) if chosen.prior_samples
                      else None, ratios={} if chosen.fold_after_widening or chosen.per_regime else ratios)
    # The check on the held-out part: a detector on the new model, each log's rest from where the cut falls. A
    # model from a few minutes of logs understates the tails of the residuals; where the held-out part raises an
    # event (or too many samples over the threshold), the model is widened (variance x2, x4, ...) until it raises
    # none, and the profile says by how much.
    def check(candidate: Any, parts: Sequence[Sequence[tuple[Any, Any]]] | None = None) -> tuple[int, int, int, float]:
        samples = exceed = events = 0
        held_s = 0.0
        for part in held if parts is None else parts:
            if not part:
                continue
            det = Detector(candidate, DetectorSettings(frame=frame))
            held_s += part[-1][0].t - part[0][0].t
            for real, twin in part:
                result = det.step(real, twin)
                if result.md2 is not None:
                    samples += 1
                    exceed += bool(result.exceed)
                events += result.anomaly is not None
        return samples, exceed, events, held_s

    samples, exceed, events, held_s = check(model)
    first_events = events
    share = MAX_EXCEED_SHARE if chosen.exceed_share is None else chosen.exceed_share
    widen = 1.0
    base = model
    regime_factors: dict[str, Any] = {}
    for factor in () if chosen.per_regime else WIDENING:
        if quiet(samples, exceed, events, share):
            break
        widen, model = factor, widened(base, factor)
        samples, exceed, events, held_s = check(model)
    if chosen.per_regime and (ratios or not quiet(samples, exceed, events, share)):
        from aura.commission_model import regime_widening

        model, regime_factors, _ = regime_widening(
            base, held, lambda m: Detector(m, DetectorSettings(frame=frame)), steps=WIDENING, share=share,
            start=ratios, per_channel=chosen.per_channel, margin=chosen.margin)
        widen = max(float(v.max()) for v in regime_factors.values())
        samples, exceed, events, held_s = check(model)
    elif chosen.fold_after_widening and ratios:
        from aura.commission_model import at_least, inflated

        model = inflated(base, at_least(ratios, widen, base.regimes))
        samples, exceed, events, held_s = check(model)
    bounded: list[str] = []
    worth: dict[str, dict[str, float]] = {}
    if chosen.effective and not regime_factors:
        bounded_thin: list[str] = []
        from aura.commission_model import at_least, scaled
        from aura.effective_n import effective, honest_factors, residual_logs
        from aura.effective_n import report as said_of

        counted = effective(residual_logs(train, channels, HEADING), channels)
        floor = at_least(ratios if chosen.fold_after_widening else {}, widen, base.regimes)
        honest = honest_factors(counted, floor, base.regimes)
        model = scaled(base, honest)
        if chosen.correlations:
            from aura.effective_n import shrunk

            model = shrunk(model, counted)
        if chosen.thin:
            from aura.effective_n import thin_regimes

            model = thin_regimes(model, counted)
            added = sorted(set(model.regimes) - set(base.regimes))
            bounded_thin = ["  too thin for statistics of their own, the pooled ones widened by their own samples: "
                            + ", ".join(added)] if added else []
        samples, exceed, events, held_s = check(model)
        bounded = said_of(counted, honest, floor) + bounded_thin
        worth = {r: {c: round(float(n), 1) for c, n in zip(channels, v, strict=True)} for r, v in counted.n_eff.items()}

    def passes(candidate: Any, part: Sequence[tuple[Any, Any]]) -> bool:
        n, over, raised, _ = check(candidate, [part])
        return quiet(n, over, raised, share)

    across = cross_check([Path(p).stem for p in logs], per_log, pairs, make_model=make_model, passes=passes,
                         factors=WIDENING)
    if chosen.across and across is not None and (need := across.widened or WIDENING[-1]) > widen:
        widen, model = need, widened(base, need)
        samples, exceed, events, held_s = check(model)
    from aura.services.detector.response import checked, fit_responses, response_runs

    def answers(parts: Sequence[Sequence[tuple[Any, Any]]]) -> Any:
        return response_runs(parts, channels, transient_s=TRANSIENT_S, deadband_us=DEADBAND_US)

    # The response test's statistics from the fitting part, checked (and widened) on the held-out part.
    responses = checked(fit_responses(channels, answers(train)), channels, answers(held),
                        DetectorSettings().response_threshold)
    model = msgspec.structs.replace(model, responses=responses)
    seen = coverage([pair for p in pairs for pair in p])
    knobs = {k: Knob(value=round(v, 4), std=round(report.std.get(k, math.nan), 4), unit=ALL_KNOBS[k].unit,
                     at_bound=k in report.at_bound,
                     determined=k not in report.at_bound and math.isfinite(report.std.get(k, math.nan))
                     and report.std.get(k, math.inf) <= 0.25 * ALL_KNOBS[k].span)
             for k, v in report.knobs.items()}
    summary = FitSummary(
        knobs=knobs, notes=list(report.notes), holdout_rms_before=report.before, holdout_rms_after=report.after,
        holdout_samples=samples, holdout_exceed_share=round(exceed / samples, 5) if samples else 0.0,
        holdout_events=events, holdout_minutes=round(held_s / 60.0, 2), coverage_min=seen, needs=still_needed(seen),
        widened=widen, holdout_events_unwidened=first_events, version=PROFILE_VERSION,
        across_logs_widened=across.widened if across else None, across_logs=across.folds if across else {},
        effective_samples=worth,
    )  # fmt: skip
    profile = VehicleProfile(
        name=name, frame=frame, twin=twin_overrides, current=current_sensor([p for part in pairs for p in part], frame),
        provenance=Provenance(logs=[str(p) for p in logs], command=command, aura_version=_version(),
                              created=dt.datetime.now(dt.UTC).isoformat(timespec="seconds"), base_params=base_name),
        fit=summary,
    )  # fmt: skip
    floored = {k: round(v, 2) for k, v in sorted(ratios.items(), key=lambda kv: -kv[1]) if v > 1.0}
    said = ["  the model's regimes widened to what each log held out of a model of the others showed: "
            + ", ".join(f"{k} {v:g}x" for k, v in floored.items())] if floored and not regime_factors else []
    said += [f"  regime {k} widened on the held-out part: " + ", ".join(
        f"{c} {f:.3g}x" for c, f in zip(channels, v, strict=True) if f > 1.0) for k, v in regime_factors.items()
        if float(v.max()) > 1.0]
    said += bounded
    said += [f"  the response test learnt {axis}: gain {r.gain:+.3f}, spread {r.sigma:.4g} over {r.samples} samples"
             + (f", widened {r.widened:g}x on the held-out part" if r.widened != 1.0 else "")
             for axis, r in responses.items()]
    return Commissioned(fitted, model, profile, report, lines=_lines(profile, report, bool(regime_factors)) + said)


def _lines(profile: Any, report: Any, per_regime: bool = False) -> list[str]:
    f = profile.fit
    out = [f"vehicle {profile.name} ({profile.frame}); twin driven by {profile.twin.get('input', 'pilot')}"]
    for name, k in f.knobs.items():
        flag = " AT ITS BOUND" if k.at_bound else ("" if k.determined else " ill-determined")
        out.append(f"  {name:16s} {k.value:+.4g} +- {k.std:.2g} ({k.unit}){flag}")
    out += [f"  note: {n}" for n in f.notes]
    if math.isfinite(report.cost_before):
        out.append(f"  twin held-out normalised cost {report.cost_before:.4g} -> {report.cost_after:.4g}")
    if f.widened != 1.0:
        out.append(f"  the detector's model raised {f.holdout_events_unwidened} events on the held-out part, or had "
                   f"more "
                   f"than {100 * MAX_EXCEED_SHARE:g}% of its samples over the threshold: "
                   + ("the regimes that did widened, at most " if per_regime else "its variance widened ")
                   + f"{f.widened:g}x (longer nominal logs narrow it)")
    out.append(f"  detector on the held-out {f.holdout_minutes:.1f} min: {f.holdout_events} events, "
               f"{100 * f.holdout_exceed_share:.2f}% of {f.holdout_samples} samples over the threshold")
    if f.across_logs:
        folds = ", ".join(f"{k} {'more than ' + format(WIDENING[-1], 'g') if v is None else format(v, 'g')}x"
                          for k, v in f.across_logs.items())
        out.append(f"  each log held out of a model of the others needed its variance widened by: {folds}"
                   + ("" if f.across_logs_widened is not None and f.across_logs_widened <= f.widened else
                      f" (this profile: {f.widened:g}x): a dive unlike these logs may raise false alarms; "
                      "commission on more dives"))
    c = profile.current
    out.append("  battery current: " + (f"reported = {c.offset_a:+.2f} A + {c.scale:.3f} x the T200 table "
                                        f"(rms {c.rms_a:.2f} A)" if c is not None else
                                        "not learnt (the logs do not vary the draw enough): draw cues left out"))
    out.append("  seen: " + ", ".join(f"{v:.1f} min {k}" for k, v in f.coverage_min.items()))
    out += [f"  still needed: {n}" for n in f.needs] or ["  every manoeuvre seen long enough"]
    return out


def _reused_report(reuse: Any) -> Any:
    """A FitReport standing for the fit a profile already holds (its parameters, knobs and notes)."""
    from aura.common.vehicle import load_params
    from aura.services.twin.fit import FitReport

    f = reuse.profile.fit
    return FitReport(params=load_params(reuse.twin_params), knobs={k: v.value for k, v in f.knobs.items()},
                     before=f.holdout_rms_before, after=f.holdout_rms_after, cost_before=math.nan, cost_after=math.nan,
                     evaluations=0, fit_samples=0, holdout_samples=0,
                     notes=[n for n in f.notes if "widened" not in n], std={k: v.std for k, v in f.knobs.items()},
                     at_bound=[k for k, v in f.knobs.items() if v.at_bound])


def write(made: Commissioned, folder: Path) -> Path:
    from aura.common.profile import MODEL_FILE, TWIN_FILE, save_profile

    folder.mkdir(parents=True, exist_ok=True)
    made.params.save(folder / TWIN_FILE)
    made.model.save(folder / MODEL_FILE)
    return save_profile(folder, made.profile)


_TMP: list[Any] = []


def _save_tmp(params: Any) -> str:
    """The fitted set as a file the replay's twin loads (it loads parameters by name or path)."""
    import tempfile

    handle = tempfile.NamedTemporaryFile(prefix="aura-commission-", suffix=".toml", delete=False)  # noqa: SIM115
    handle.close()
    params.save(handle.name)
    _TMP.append(handle.name)
    return handle.name


class _Quiet:
    """The twin's per-kind warnings were said once already by the fit."""

    def __enter__(self) -> None:
        import logging

        self._log = logging.getLogger("aura.twin")
        self._level = self._log.level
        self._log.setLevel(logging.ERROR)

    def __exit__(self, *_: object) -> None:
        self._log.setLevel(self._level)
        for name in _TMP:
            Path(name).unlink(missing_ok=True)
        _TMP.clear()


def setup_for(recordings: Sequence[Any], name: str, *, quick: bool = False, keep: Path | None = None,
              model_policy: Any = None) -> Any:
    """A bench's Setup (`aura bench logs`) on a vehicle commissioned on these recordings. With `keep`, the profile
    is kept in that folder under `name`, and one already there made from the same logs is used as it is; with
    `model_policy` too, only its twin fit is, the model made again under that policy into a folder of its own."""
    import tempfile

    from aura.common.profile import ProfileError, detector_settings, load_profile
    from aura.lab.bench.logs import Setup
    from aura.services.detector.model import load_model

    folder = Path(keep) if keep is not None else Path(tempfile.mkdtemp(prefix="aura-profile-"))
    logs = [str(r.path) for r in recordings]
    reuse = None
    try:
        reuse = load_profile(name, folder)
        if reuse.profile.provenance.logs != logs:
            reuse = None
    except ProfileError:
        pass
    if model_policy is not None and keep is not None and (reuse is None or reuse.profile.fit.version !=
                                                          PROFILE_VERSION):
        setup_for(recordings, name, quick=quick, keep=keep)  # the kept profile stays one made as by default
        reuse = load_profile(name, folder)
    if reuse is None or reuse.profile.fit.version != PROFILE_VERSION or model_policy is not None:
        made = commission([r.path for r in recordings], name, frame=recordings[0].frame,
                          fit_seconds=60.0 if quick else FIT_SECONDS,
                          max_evaluations=15 if quick else MAX_EVALUATIONS, command="aura bench logs", reuse=reuse,
                          model_policy=model_policy)
        if model_policy is not None:
            folder = Path(tempfile.mkdtemp(prefix="aura-profile-"))
        write(made, folder / name)
    loaded = load_profile(name, folder)
    detector = {k: v for k, v in detector_settings(loaded).items() if k not in ("model", "frame")}
    return Setup(name, loaded.twin_params, load_model(loaded.model), twin=dict(loaded.profile.twin),
                 detector=detector, profile=loaded.profile)


def commission_command(  # noqa: PLR0917 (a typer command: one parameter per option)
    logs: Annotated[list[Path], typer.Argument(help="Nominal .tlog logs of the vehicle, armed and submerged.")],
    name: Annotated[str, typer.Option("--name", help="The vehicle's name (its profile's folder).")] = "rov1",
    out_dir: Annotated[Path | None, typer.Option(
        "--dir", help="Where profiles live [default: the config's [vehicle] dir].")] = None,
    frame: Annotated[str | None, typer.Option(
        "--frame", help="vectored or vectored_6dof [default: the logs'].")] = None,
    params: Annotated[str | None, typer.Option("--params", help="The parameter set to start the fit from.")] = None,
    fit_seconds: Annotated[float, typer.Option(
        "--fit-seconds", min=10.0, help="At most this much of each log enters the twin fit.")] = FIT_SECONDS,
    max_evaluations: Annotated[int, typer.Option("--max-evaluations", min=1, help="Twin runs the fit may take.")] = (
        MAX_EVALUATIONS),
    config: ConfigOption = None,
    log_level: LogLevelOption = "WARNING",
) -> None:
    """Commission a vehicle: fit its twin, model its residuals, check both, write one profile."""
    from aura.common.config import ConfigError, load_section
    from aura.common.logs import setup_logging
    from aura.common.profile import VehicleSettings
    from aura.services.detector.model import ModelError
    from aura.services.twin.fit import FitError

    setup_logging(log_level)
    for path in logs:
        if not path.is_file():
            raise typer.BadParameter(f"no such log file: {path}", param_hint="LOGS")
    try:
        settings = load_section("vehicle", VehicleSettings, file=config)
        made = commission(logs, name, frame=frame, params=params, fit_seconds=fit_seconds,
                          max_evaluations=max_evaluations, command=" ".join(["aura", *sys.argv[1:]]))
        where = write(made, (out_dir or Path(settings.dir)) / name)
    except (ConfigError, FitError, ModelError, ValueError, OSError) as exc:
        typer.echo(f"aura commission: {exc}", err=True)
        raise typer.Exit(2) from None
    for line in made.lines:
        typer.echo(line)
    typer.echo(f"wrote {where.parent} (load it with --vehicle {name} or [vehicle] profile = \"{name}\")")
