"""A ground station's log, with the pilot's channels at ArduSub's default 2 Hz: the twin learns of a stick
change up to half a second late, and that is not an anomaly of the vehicle."""

import math
from pathlib import Path

import pytest

from aura.common.channels import PILOT_CHANNELS
from aura.common.schemas import Reading, Telemetry
from aura.pipeline import replay
from aura.services.detector.config import DetectorSettings
from aura.services.detector.detector import Detector
from aura.services.detector.model import default_model
from aura.services.detector.regimes import RegimeTracker
from aura.sim.run import record
from aura.sim.simulation import Simulation
from aura.sim.vehicle_link import VehicleLink


def _ground_station_log(path: Path, seconds: float, pilot: str, seed: int, faults: tuple[str, ...] = (),
                        fault_at: float = 0.0) -> None:
    """The simulator's link as a ground station records it: nobody asked for AURA's rates, so RC_CHANNELS
    and SERVO_OUTPUT_RAW come at ArduSub's defaults."""
    sim = Simulation("bluerov2", pilot=pilot, seed=seed, faults=faults, fault_at=fault_at)
    record(VehicleLink(sim), path, seconds, epoch=1.7e9)


def _onsets(path: Path, settings: DetectorSettings) -> list[float]:
    detector = Detector(default_model("vectored"), settings, vehicle="rov1")
    return [r.anomaly.onset_t for real, twin in replay(str(path))
            if (r := detector.step(real, twin)).anomaly is not None]


@pytest.mark.slow
def test_stick_changes_the_twin_saw_late_raise_nothing_and_a_fault_is_still_raised(tmp_path: Path) -> None:
    nominal = tmp_path / "yaw.tlog"
    _ground_station_log(nominal, 60.0, "yaw", seed=702)
    blind = DetectorSettings(max_stick_gap_s=1e9)  # as if every stick change had been seen in time
    assert len(_onsets(nominal, blind)) >= 2  # the turns' starts and ends, on a healthy vehicle
    assert _onsets(nominal, DetectorSettings()) == []

    faulty = tmp_path / "snag.tlog"
    _ground_station_log(faulty, 40.0, "transit", seed=36, faults=("tether_snag:force=40,azimuth=90",), fault_at=25.0)
    assert [round(t) for t in _onsets(faulty, blind)] == [5, 25]  # the forward stick at 5 s, the snag
    onsets = _onsets(faulty, DetectorSettings())
    assert len(onsets) == 1 and 25.0 <= onsets[0] <= 25.5


def _sample(t: float, forward: float, sent: float) -> Telemetry:
    """A real sample whose pilot channels the vehicle sent at ``sent``: the forward stick at ``forward`` µs."""
    values = {name: Reading(value=forward if name == "pilot_forward" else 1500.0, msg="RC_CHANNELS", field=name,
                            unit="us", age=round(t - sent, 6))
              for name in PILOT_CHANNELS}
    return Telemetry(t=t, mode="ALT_HOLD", armed=True, values=values)


def _unseen(samples: list[Telemetry]) -> list[bool]:
    settings = DetectorSettings()
    tracker = RegimeTracker(max_stick_gap_s=settings.max_stick_gap_s, unseen_sticks_s=settings.unseen_sticks_s)
    out = []
    for sample in samples:
        tracker.regime(sample)
        out.append(tracker.sticks_unseen(sample.t))
    return out


def test_a_stick_change_seen_late_is_one_the_twin_is_still_catching_up_with() -> None:
    ticks = [round(0.1 * i, 1) for i in range(60)]

    def every_half_second(t: float) -> float:  # when the vehicle last sent RC_CHANNELS, at 2 Hz
        return 0.4 + 0.5 * math.floor((t - 0.4) / 0.5)

    # the forward stick moved at 2.0 s; at 2 Hz the first RC_CHANNELS to show it was sent at 2.4 s
    late = _unseen([_sample(t, 1700.0 if every_half_second(t) >= 2.0 else 1500.0, sent=every_half_second(t))
                    for t in ticks])
    assert not late[23] and late[24] and late[43] and not late[44]  # from 2.4 s, for 2 s
    # at 10 Hz the same change is seen at once
    assert not any(_unseen([_sample(t, 1700.0 if t >= 2.0 else 1500.0, sent=t) for t in ticks]))
