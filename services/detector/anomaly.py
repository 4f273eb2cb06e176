"""The `aura.anomaly/1` payload: MD², threshold, shares, and the signature in the vehicle's own terms."""

import math
import statistics
from collections.abc import Sequence

from aura.common.channels import CHANNELS, FRAME_THRUSTERS, SERVO_CHANNELS, Channel
from aura.common.schemas import (
    Anomaly,
    AnomalyTest,
    DepthsApart,
    FieldStep,
    Gate,
    HeldVelocity,
    SignatureEntry,
    Telemetry,
    TracePoint,
)
from aura.common.thruster import draw

DRAW = CHANNELS["battery_current"]
# The readings this long before onset and earlier are the vehicle's own draw against the table: the
# onset is the detector's estimate, and a fault that began a little before it must not enter the offset.
DRAW_BASELINE_GAP_S = 1.0
# Older readings are out of step with the rest: a ground station's log has SYS_STATUS at 1 Hz, and a current
# read before the outputs changed would pass for a draw missing from them.
DRAW_MAX_AGE_S = 0.25
# A current sensor's reading may be this far off as a share of the draw (its shunt, an AMP_PERVLT never
# calibrated): of a difference that came with a change of the table's draw, this share of the change is
# no evidence. The offset from before onset takes care of the rest.
DRAW_SENSOR_GAIN = 0.1

# The paper's signature always names every thruster output, VFR_HUD's heading and speed and
# GLOBAL_POSITION_INT's relative altitude; other channels join when they carry part of MD².
PAPER_CHANNELS: tuple[str, ...] = (*SERVO_CHANNELS, "heading", "groundspeed", "depth")


def _deviation(ch: Channel, expected: float, observed: float) -> float:
    if ch.name == "heading":
        return (observed - expected + 180.0) % 360.0 - 180.0
    if ch.angle:
        return (observed - expected + math.pi) % (2.0 * math.pi) - math.pi
    return observed - expected


def signature(real: Telemetry, twin: Telemetry, contributions: dict[str, float], share: float,
              baseline: dict[str, float] | None = None) -> list[SignatureEntry]:
    """Expected (twin) against observed (real) for the paper's channels and the big contributors.

    Entries come by share of MD², largest first; a channel absent on either side is left out, except that a
    channel the twin does not predict (the outputs, for a twin driven by them) is expected at its `baseline`,
    what the vehicle showed before onset: an autopilot compensating a fault moves its outputs from there.
    """
    names = [c for c, v in sorted(contributions.items(), key=lambda kv: -kv[1]) if v >= share]
    names += [c for c in PAPER_CHANNELS if c not in names]
    entries = []
    for name in names:
        ch = CHANNELS.get(name)
        a, b = real.get(name), twin.get(name)
        if b is None and baseline:
            b = baseline.get(name)
        if ch is None or a is None or b is None or not (math.isfinite(a) and math.isfinite(b)):
            continue
        expected, observed = ch.as_mavlink(b), ch.as_mavlink(a)
        entries.append(SignatureEntry(
            channel=name, mavlink_msg=ch.mavlink_msg, field=ch.field, unit=ch.mavlink_unit,
            expected=expected, observed=observed, deviation=_deviation(ch, expected, observed),
        ))  # fmt: skip
    return entries


def draw_entry(
    window: Sequence[tuple[Telemetry, Telemetry]], onset_t: float, frame: str | None, current_scale: float = 1.0
) -> SignatureEntry | None:
    """The battery current since onset against what the thruster outputs ask of it by the T200 table.

    A thruster that gives no thrust (an ESC failed open, a cut cable) draws nothing while its output is
    still commanded; a pull from outside leaves every thruster drawing what its output asks. The table
    knows neither the electronics' own draw nor how far off the vehicle's current sensor reads, so the
    expected value carries the offset the vehicle showed before onset, and leaves out what the sensor's gain
    error could make of a change of the draw since. None without the readings. A sensor whose scale against
    the table commissioning learnt (`current_scale`: reported = offset + scale x table) is read in the table's
    units, its readings divided by that scale, so that a missing draw compares with a thruster's.
    """
    n = FRAME_THRUSTERS.get(frame or "")
    if n is None:
        return None
    outputs = SERVO_CHANNELS[:n]
    before: list[tuple[float, float]] = []  # (the reading less the table's draw, the table's draw)
    after: list[tuple[float, float]] = []  # (the table's draw, the reading)
    for real, _ in window:
        fresh = [r.value for name in (DRAW.name, "battery_voltage", *outputs)
                 if (r := real.values.get(name)) is not None and r.age <= DRAW_MAX_AGE_S and math.isfinite(r.value)]
        if len(fresh) < n + 2:
            continue
        current, voltage, *pwm = fresh
        current /= current_scale
        table = draw(pwm, voltage)
        if real.t < onset_t - DRAW_BASELINE_GAP_S:
            before.append((current - table, table))
        elif real.t >= onset_t:
            after.append((table, current))
    if not before or not after:
        return None
    # Medians: the current and the outputs come in messages of their own, and a reading taken out of step
    # with an output that jumped must not count as a missing (or extra) draw.
    offset, table_before = (statistics.median(column) for column in zip(*before, strict=True))
    missing = statistics.median(table + offset - current for table, current in after)
    change = statistics.median(table for table, _ in after) - table_before
    missing = math.copysign(max(0.0, abs(missing) - DRAW_SENSOR_GAIN * abs(change)), missing)
    observed = DRAW.as_mavlink(statistics.median(current for _, current in after))
    expected = observed + DRAW.as_mavlink(missing)
    return SignatureEntry(channel=DRAW.name, mavlink_msg=DRAW.mavlink_msg, field=DRAW.field, unit=DRAW.mavlink_unit,
                          expected=expected, observed=observed, deviation=observed - expected)


def _before(window: Sequence[tuple[Telemetry, Telemetry]], onset_t: float, frame: str | None) -> dict[str, float]:
    """Each thruster output's median before onset, where the twin does not predict it (a servo-driven twin)."""
    outputs = SERVO_CHANNELS[:FRAME_THRUSTERS.get(frame or "", 0)]
    seen: dict[str, list[float]] = {}
    for real, twin in window:
        if real.t >= onset_t - DRAW_BASELINE_GAP_S:
            break
        for name in outputs:
            value = real.get(name)
            if twin.get(name) is None and value is not None and math.isfinite(value):
                seen.setdefault(name, []).append(value)
    return {name: statistics.median(values) for name, values in seen.items()}


def _decimate(items: Sequence[tuple[Telemetry, Telemetry]], limit: int) -> list[tuple[Telemetry, Telemetry]]:
    if len(items) <= limit:
        return list(items)
    step = len(items) / limit
    picked = [items[int(i * step)] for i in range(limit - 1)]
    return [*picked, items[-1]]  # the detection sample is always kept


def build_anomaly(
    *,
    event_id: str,
    vehicle: str,
    seq: int,
    onset_t: float,
    detected_t: float,
    md2: float,
    threshold: float,
    dof: int,
    p_value: float,
    contributions: dict[str, float],
    real: Telemetry,
    twin: Telemetry,
    frame: str | None,
    gated: list[Gate],
    trace: list[tuple[float, float]],
    window: Sequence[tuple[Telemetry, Telemetry]],
    max_window: int,
    share: float,
    held: HeldVelocity | None = None,
    current_scale: float | None = 1.0,
    depths: DepthsApart | None = None,
    field: FieldStep | None = None,
    test: AnomalyTest = "residual",
) -> Anomaly:
    """The event's payload; `current_scale` None leaves the battery current's entry out (a sensor not known);
    `test`: the test that raised it; `depths`, `field`: the depths and compass tests' readings."""
    kept = _decimate(window, max_window)
    entries = signature(real, twin, contributions, share, baseline=_before(window, onset_t, frame or real.frame))
    drawn = None if current_scale is None else draw_entry(window, onset_t, frame or real.frame, current_scale)
    if drawn is not None:
        entries.append(drawn)
    return Anomaly(
        vehicle=vehicle, t=detected_t, seq=seq, id=event_id, onset_t=onset_t, detected_t=detected_t,
        md2=md2, threshold=threshold, dof=dof, p_value=min(1.0, max(0.0, p_value)),
        contributions=contributions, signature=entries,
        mode=real.mode, frame=frame or real.frame, gated=gated,
        test=test,
        held=held, depths=depths, field=field,
        trace=[TracePoint(t, m) for t, m in trace],
        window_real=[a for a, _ in kept], window_twin=[b for _, b in kept],
    )  # fmt: skip
