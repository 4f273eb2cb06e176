"""The lab: what measures AURA and what stands in for its surroundings, apart from what runs on a vehicle.

- `bench/`: `aura bench NAME` (`bench/cli.py` lists them), each bench a module with `run(quick, seed) -> dict`.
- `calibrate/`: `aura calibrate-cues` and `aura calibrate-cases`, fitting and scoring the rules backend on the
  simulator's anomalies (seeded below the benches' seeds).
- `evaluation.py`: the paper's scripted operator and CSS rubric.
- `topside.py`: memory, Agent A and Agent B's dialogs wired in one process, with every payload recorded.
- `fakes/`: the Ollama-API test server (`python -m aura.lab.fakes.ollama_server`), typical anomalies, memory's
  synthetic anomalies, Agent B's example characterisations.

Services and `common/` never import it; it imports anything.
"""
