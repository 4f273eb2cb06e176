"""The detector's settings: the `[detector]` section of AURA's configuration file."""

from typing import Annotated, Literal

import msgspec

# The detector's tests, as an event is put down to them.
TestName = Literal["residual", "hold", "outputs", "depths", "compass", "response"]
Positive = Annotated[float, msgspec.Meta(gt=0.0)]
NonNegative = Annotated[float, msgspec.Meta(ge=0.0)]


class DetectorSettings(msgspec.Struct, kw_only=True, forbid_unknown_fields=True):
    # The normative model file; None takes the shipped default for `frame`.
    model: str | None = None
    frame: str = "vectored"
    # The twin was fitted to this vehicle (`aura twin fit`): the shipped default is then the model made for
    # fitted twins (`aura calibrate --commissioned`), whose residuals are tighter.
    commissioned: bool = False
    # What the model must have been calibrated for; None accepts what the file says.
    twin_mode: str | None = None
    reanchor: str | None = None
    # The battery current's entry in an anomaly (the draw cues): the reading against the T200 table's draw of
    # the outputs. A real vehicle's sensor reads off the table by a scale (ArduSub SITL: 2.7x) that
    # `aura commission` learns; draw = false leaves the entry out where it is not known.
    draw: bool = True
    # Channels of the model the detector does not test (the marginal of the rest): what the twin cannot know
    # on this vehicle. deploy/aura.toml leaves out the attitude a vehicle not commissioned is followed in
    # (`[twin] follow`); empty: every channel of the model.
    leave_out: list[str] = []
    current_scale: Positive = 1.0
    # Per-sample false-alarm probability of the chi-squared threshold.
    false_alarm_probability: Annotated[float, msgspec.Meta(gt=0.0, lt=0.5)] = 1e-8
    # k of the last n samples must exceed the threshold before an event is raised.
    persistence_k: Annotated[int, msgspec.Meta(ge=1)] = 3
    persistence_n: Annotated[int, msgspec.Meta(ge=1)] = 5
    # Evidence-weighted persistence (services/detector/evidence.py): an event also when the window's statistics over
    # their thresholds (MD² scale) sum to k, over at least evidence_min exceedances, for the tests listed here; the
    # others count as the k-of-n. Not the residual test: on the simulator's 29.8 h of commissioned nominal running
    # its misfit with the twin gave 31 false alarms on the rule against the k-of-n's 8, where the tests that need no
    # twin's state are 0.1 s sooner at no measured cost (EVALUATION.md, "The evidence rule for the tests that do not
    # read the twin"). [] is the plain k-of-n.
    evidence: list[TestName] = msgspec.field(default_factory=lambda: ["hold", "outputs", "depths", "compass"])
    evidence_min: Annotated[int, msgspec.Meta(ge=1)] = 2
    # The hold test (services/detector/hold.py): an event when the vehicle's own settled velocity changes
    # under unchanged sticks. hold_sigma (m/s) is that change's spread in nominal running, which
    # `aura bench detect` reports as hold.nominal_sigma; raise it for a noisier velocity source.
    hold: bool = True
    hold_sigma: Positive = 0.018
    # The outputs test (services/detector/outputs.py): an event when the autopilot's thruster outputs step away from
    # where they settled under a held mode and unchanged sticks (a fault its controller hides from the motion).
    # outputs_threshold is on the step's MD in units of the outputs' own wander (not MD²), set from nominal running:
    # on ArduSub SITL at most 4.5 in 260 s of held stretches (p99.9 4.4), so 6.0 (EVALUATION.md).
    outputs: bool = True
    outputs_threshold: Positive = 6.0
    # The depths test (services/detector/depths.py): an event when a vehicle's two water-pressure sensors part (a
    # depth sensor drifting, which the depth hold hides); silent until the data show both follow the depth. Its
    # threshold is on |z|, the difference's step in units of its standard error: on ArduSub SITL's nominal dives at
    # most 3.4, so 5.0 (EVALUATION.md).
    depths: bool = True
    depths_threshold: Positive = 5.0
    # The compass test (services/detector/compass.py): an event when the strength of the field the compass reads
    # (RAW_IMU) steps under held sticks: steel, a magnet or a current near the compass, which the heading shows only
    # as the EKF turns to it. Its threshold is on |z|, the strength's step in units of its standard error, with a
    # step of 15 mG at least (EVALUATION.md, "The compass's field").
    compass: bool = True
    compass_threshold: Positive = 8.0
    # The response test (services/detector/response.py): an event when, under one held stick, the vehicle answers it
    # (turn rate, surge, climb) less than its twin for the same outputs, beyond what commissioning learnt of this
    # twin; on a model without commissioning's response statistics it is silent. Its threshold is on the shortfall's
    # window mean in units of its commissioning spread (EVALUATION.md).
    response: bool = True
    response_threshold: Positive = 6.0
    # After an event, MD² must stay below the threshold this long (vehicle time) to re-arm.
    rearm_s: NonNegative = 5.0
    # No detection this long after arming or a mode change.
    settling_s: NonNegative = 3.0
    # The pilot's sticks reach the twin in RC_CHANNELS. AURA's own link asks for it at 10 Hz, and the shipped
    # models were calibrated so; a ground station's log often has it at 2 Hz, and the twin then flies on the
    # old sticks for up to half a second after the pilot moved them. A stick change that shows only this long
    # (s) after the reading before it holds detection off for unseen_sticks_s (gate sticks_unseen).
    max_stick_gap_s: Positive = 0.25
    unseen_sticks_s: NonNegative = 2.0
    # Shallower than this (m, depth positive down) the vehicle may breach: no detection.
    surface_depth: NonNegative = 0.3
    # A reading older than this (s) counts as missing.
    max_age_s: Positive = 1.0
    # A real and a twin sample pair when their t agree within this (s).
    pair_tolerance_s: Positive = 0.005
    # A real sample whose twin has sent nothing for this long (s of wall time) is dropped (gate no_partner); a twin
    # that is only behind, as when a log is replayed faster than it predicts, is waited for.
    partner_timeout_s: Positive = 0.5
    # Exponentially weighted adaptation rate under operator-verified nominal running, per sample of a regime:
    # a time constant of 2,000 samples (200 s at 10 Hz). At 0.002 (500 samples) a regime forgot the model
    # within minutes and learnt whatever it saw last: after a ten-minute adaptation dive, 12 false alarms on
    # development seeds in 15 nominal hours where the unadapted detector raised none (0 at 0.0005).
    alpha: Annotated[float, msgspec.Meta(gt=0.0, lt=1.0)] = 0.0005
    # Where the adapted mean and covariance survive a restart; None keeps them in memory only.
    state_file: str | None = None
    # Save the adapted state at most this often (vehicle time, s).
    save_every_s: Positive = 10.0
    # Raw samples kept in an anomaly: this long before onset (s), at most max_window samples each.
    window_before_s: NonNegative = 3.0
    max_window: Annotated[int, msgspec.Meta(ge=1)] = 80
    # MD² trace in an anomaly: this long before detection (s).
    trace_s: NonNegative = 10.0
    # Signature: the paper's channels always, and any other channel with at least this share of MD².
    signature_share: Annotated[float, msgspec.Meta(ge=0.0, le=1.0)] = 0.05
    # Residual windows of events kept for a later false_alarm mark.
    keep_events: Annotated[int, msgspec.Meta(ge=0)] = 20
    keep_event_samples: Annotated[int, msgspec.Meta(ge=0)] = 500

    def __post_init__(self) -> None:
        if self.persistence_k > self.persistence_n:
            raise ValueError("persistence_k must not exceed persistence_n")
