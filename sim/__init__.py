"""The simulator: a BlueROV2 with faults, flown by a scripted pilot, read by noisy sensors.

It builds on the vehicle model the twin shares (`aura.common.vehicle`); nothing outside the simulator, the
lab and the in-process pipeline imports it.

- `Simulation(params, pilot="mission", faults=["thruster_failure:thruster=3"], fault_at=60, seed=1)`
  (`simulation.py`): `.step() -> Sample` advances one control period `.dt` (0.02 s: physics 250 Hz,
  controller and hydrodynamic wrench 50 Hz, damping exact at steady state); `.run(duration, every)` yields
  Samples. A Sample holds `t`, `mode`, `armed`, `rc` (RC 1-6), `servo` (SERVO_OUTPUT_RAW), `measured`
  (Measurement: roll, pitch, yaw, p, q, r, depth, climb, heading, pressure_depth, vn, ve, vd, voltage,
  current), `true` (TrueState), `voltage`, `current` (the thrusters' true draw), `faults`. With
  `pilot=None`, drive it with `.command(mode, rc, armed)`.
- `LinkModel(frame=..., rates=ARDUSUB_RATES, publish_hz=10)(sample) -> Telemetry | None` (`link_model.py`):
  what `aura telemetry` would publish for a Sample (each message at its own rate, values with their age),
  for feeding the twin and calibrating the detector without MAVLink; `sample_values(sample)`.
- `parse_fault(spec, onset)`, `FaultSet`, `FAULT_PARAMETERS` (`OUTSIDE_TAXONOMY`) (`faults.py`);
  `profile(name)` and `PROFILES` (hover, descend, yaw, transit, mission) (`pilot.py`);
  `Sensors`/`Noise`/`QUIET` (`sensors.py`).
- `aura sim` (`cli.py`, `run.py`): the simulated vehicle speaking ArduSub MAVLink over UDP (`vehicle_link.py`).
"""
