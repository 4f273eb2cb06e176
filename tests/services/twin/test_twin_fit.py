"""`aura twin fit`: known parameters come back from simulated logs; a real ArduSub log runs through."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from aura.common.vehicle import load_params
from aura.services.twin.cli import app
from aura.services.twin.fit import KNOBS, FitError, apply_knobs, detect_directions, fit
from aura.services.twin.tlog import read_tlog
from aura.sim.link_model import FAST_RATES, LinkModel
from aura.sim.pilot import Rc
from aura.sim.simulation import Simulation

# The real ArduSub log beside the checkout (../shared), wherever the checkout is.
SMALL_TLOG = next((p for p in (Path(__file__).resolve().parents[4] / "shared/data/ardusub/small.tlog",
                          Path("/work/shared/data/ardusub/small.tlog")) if p.is_file()),
             Path("/work/shared/data/ardusub/small.tlog"))
BASE = load_params("bluerov2")
SMALL_TLOG_DIRECTIONS = (-1.0, -1.0, 1.0, 1.0, -1.0, 1.0, 1.0, -1.0)
N: Rc = (1500.0, 1500.0, 1500.0, 1500.0, 1500.0, 1500.0)


def rc(**axes: float) -> Rc:
    a = {"pitch": 1500.0, "roll": 1500.0, "throttle": 1500.0, "yaw": 1500.0, "forward": 1500.0, "lateral": 1500.0,
         **axes}
    return (a["pitch"], a["roll"], a["throttle"], a["yaw"], a["forward"], a["lateral"])


# A pilot that excites surge, yaw, heave and sway in turn, in the modes the twin flies.
SCRIPT = ((4, "ALT_HOLD", N), (6, "ALT_HOLD", rc(forward=1800)), (3, "ALT_HOLD", N), (4, "STABILIZE", rc(yaw=1800)),
          (3, "ALT_HOLD", N), (4, "ALT_HOLD", rc(throttle=1300)), (3, "ALT_HOLD", N),
          (5, "STABILIZE", rc(forward=1300, yaw=1650)), (3, "ALT_HOLD", rc(lateral=1750)))  # fmt: skip
PERIOD = sum(s[0] for s in SCRIPT)


def pilot(t: float) -> tuple[str, Rc]:
    x = t % PERIOD
    for duration, mode, sticks in SCRIPT:
        if x < duration:
            return mode, sticks
        x -= duration
    return SCRIPT[-1][1], SCRIPT[-1][2]


def write_tlog(path: Path, sim: Simulation, seconds: float, stream_rate: int | None = None) -> None:
    """A .tlog of `aura sim`'s vehicle as a ground station records it: 8-byte big-endian µs timestamp,
    then the MAVLink bytes. `stream_rate` asks for every stream at that rate, as `aura telemetry` does."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    from aura.sim.run import record
    from aura.sim.vehicle_link import VehicleLink

    link = VehicleLink(sim)
    if stream_rate is not None:
        request = mavlink.MAVLink_request_data_stream_message(1, 1, 0, stream_rate, 1)
        request.pack(mavlink.MAVLink(None, srcSystem=1, srcComponent=191))
        link.handle(request)
    record(link, path, seconds, epoch=1.7e9)


def test_known_parameters_come_back_from_a_simulated_log() -> None:
    names = ["damping_surge", "damping_yaw", "buoyancy", "cog_y"]
    truth = {"damping_surge": 0.4, "damping_yaw": -0.3, "buoyancy": 0.8, "cog_y": 0.002}
    true = apply_knobs(BASE, names, [truth[n] / KNOBS[n].span for n in names])
    sim = Simulation(true, pilot=pilot, seed=1)
    link = LinkModel(frame="vectored")
    samples = [x for s in sim.run(40.0) if (x := link(s)) is not None]
    report = fit([samples], BASE, knobs=names)
    got = report.knobs
    assert got["damping_surge"] == pytest.approx(truth["damping_surge"], abs=0.15)
    assert got["cog_y"] == pytest.approx(truth["cog_y"], abs=0.001)
    assert 0.1 < got["buoyancy"] < 1.6
    assert got["damping_yaw"] < 0.0
    assert report.cost_after < report.cost_before
    assert report.params.net_buoyancy > BASE.net_buoyancy


def test_fit_of_a_sim_tlog_writes_a_file_the_twin_and_sim_load(tmp_path: Path) -> None:
    true = apply_knobs(BASE, ["buoyancy"], [0.1])  # 1 N more buoyant than the starting set
    tlog = tmp_path / "dive.tlog"
    write_tlog(tlog, Simulation(true, pilot="hover", seed=2), 20.0)
    out = tmp_path / "fitted.toml"
    result = CliRunner().invoke(app, ["fit", str(tlog), "--out", str(out), "--params", "bluerov2",
                                       "--knobs", "buoyancy,thrust"])
    assert result.exit_code == 0, result.output
    assert "held-out" in result.output
    fitted = load_params(out)
    assert fitted.frame == "vectored"
    assert fitted.net_buoyancy > BASE.net_buoyancy + 0.3
    Simulation(fitted, pilot="hover").step()


@pytest.mark.skipif(not SMALL_TLOG.is_file(), reason="the shared real ArduSub log is not here")
def test_a_real_ardusub_log_fits_on_one_part_and_reports_on_the_rest() -> None:
    log = read_tlog(str(SMALL_TLOG))
    assert len(log.samples) > 1000 and log.counts["bad_data"] > 0  # it has its bad CRCs
    assert {s.mode for s in log.samples} == {"MANUAL"}
    # Uneven rates: SERVO_OUTPUT_RAW arrives about ten times less often than ATTITUDE.
    assert log.counts["ATTITUDE"] > 5 * log.counts["SERVO_OUTPUT_RAW"]
    armed = [s.t for s in log.samples if s.armed]
    assert armed
    # It is a Heavy whose motors 1, 2, 5 and 8 are reversed (MOT_n_DIRECTION -1), as its MANUAL
    # stretches show; a start from the 6-thruster set is told it looks like a Heavy.
    heavy = load_params("heavy_vonbenzon2022")
    assert detect_directions([log.samples], heavy)[0] == SMALL_TLOG_DIRECTIONS
    assert any("vectored_6dof" in note for note in detect_directions([log.samples], BASE)[1])
    # The stretch around the armed part of the dive (the whole log takes `aura twin fit` longer).
    part = [s for s in log.samples if armed[0] - 30.0 <= s.t <= armed[-1] + 30.0]
    report = fit([part], heavy, knobs=["buoyancy"], max_evaluations=4)
    assert report.params.motor_direction == SMALL_TLOG_DIRECTIONS
    assert report.fit_samples > report.holdout_samples > 0
    assert set(report.before) >= {"roll", "depth", "yaw_rate"}
    assert all(v == v for v in report.after.values())  # no NaN
    assert report.cost_after <= report.cost_before * 1.5


def test_fit_refuses_what_it_cannot_use(tmp_path: Path) -> None:
    with pytest.raises(FitError, match="unknown knobs"):
        fit([[]], BASE, knobs=["colour"])
    with pytest.raises(FitError, match="no usable samples"):
        fit([[]], BASE)
    truncated = tmp_path / "cut.tlog"
    write_tlog(truncated, Simulation(BASE, pilot="hover"), 3.0)
    data = truncated.read_bytes()
    truncated.write_bytes(data[: len(data) // 2 + 7])
    log = read_tlog(str(truncated))
    assert log.samples and log.samples[-1].t < 3.0
    result = CliRunner().invoke(app, ["fit", str(tmp_path / "missing.tlog")])
    assert result.exit_code == 2


def terminal(p: object, axis: int, force: float) -> float:
    lin, quad = p.linear_damping[axis], p.quadratic_damping[axis]  # type: ignore[attr-defined]
    f = force * p.thrust_scale  # type: ignore[attr-defined]
    return float((-lin + (lin * lin + 4 * quad * f) ** 0.5) / (2 * quad))


def test_a_randomised_vehicle_is_recovered_where_the_log_tells(tmp_path: Path) -> None:
    """From a .tlog of `aura sim`'s MAVLink, every stream at the 10 Hz `aura telemetry` asks for."""
    true = BASE.randomised(np.random.default_rng(3))
    tlog = tmp_path / "randomised.tlog"
    write_tlog(tlog, Simulation(true, pilot=pilot, seed=1), 70.0, stream_rate=10)
    samples = read_tlog(str(tlog)).samples
    assert 600 < len(samples) < 800
    report = fit([samples], BASE, knobs=["damping_surge", "damping_sway", "damping_heave", "damping_yaw",
                                         "buoyancy", "thrust"])
    fitted = report.params
    # Net buoyancy and the surge and sway speeds a 20 N push gives: the fit lands on the true vehicle's. (The net
    # buoyancy within 0.4 of the prior's error: GLOBAL_POSITION_INT's vz is the climb's own EKF state, as on ArduSub,
    # not a second measurement of the vertical speed; this log takes it from 0.204 to 0.076 N.)
    assert abs(fitted.net_buoyancy - true.net_buoyancy) < 0.4 * abs(BASE.net_buoyancy - true.net_buoyancy)
    for axis in (0, 1):
        error_before = abs(terminal(BASE, axis, 20.0) - terminal(true, axis, 20.0))
        error_after = abs(terminal(fitted, axis, 20.0) - terminal(true, axis, 20.0))
        assert error_after < 0.3 * error_before, axis
    assert report.cost_after < report.cost_before


def test_reversed_motors_are_read_off_a_manual_log() -> None:
    reversed_ = dataclasses.replace(BASE, motor_direction=(1.0, -1.0, -1.0, 1.0, 1.0, -1.0))
    sim = Simulation(reversed_, pilot=None, seed=4)
    link = LinkModel(frame="vectored", rates=FAST_RATES, publish_hz=50.0)
    samples = []
    for sticks in (rc(forward=1700), rc(yaw=1650, lateral=1400), rc(throttle=1650, forward=1350)):
        sim.command("MANUAL", sticks, armed=True)
        samples += [x for s in sim.run(2.0) if (x := link(s)) is not None]
    directions, notes = detect_directions([samples], BASE)
    assert directions == reversed_.motor_direction
    assert notes and "1:+1 2:-1 3:-1" in notes[0]
    assert detect_directions([samples], reversed_) == (reversed_.motor_direction, [])


def test_a_knob_at_its_bound_or_untold_is_named() -> None:
    from types import SimpleNamespace

    import numpy as np

    from aura.services.twin.fit import KNOBS, _uncertainty

    # Two knobs: the first told well by the residuals (a steep column), the second barely (a flat one) and at +1.
    jac = np.array([[10.0, 0.01], [9.0, 0.0], [11.0, 0.02], [10.0, 0.01]])
    result = SimpleNamespace(jac=jac, cost=0.5 * 4 * 0.1, x=np.array([0.2, 0.99]))
    std, at_bound, ill = _uncertainty(result, ["damping_surge", "buoyancy"])
    assert at_bound == ["buoyancy"]
    assert std["damping_surge"] < 0.05 * KNOBS["damping_surge"].span
    assert ill == []  # the untold knob is reported at its bound, not twice
    result.x = np.array([0.2, 0.1])
    _, at_bound, ill = _uncertainty(result, ["damping_surge", "buoyancy"])
    assert at_bound == [] and ill == ["buoyancy"]
