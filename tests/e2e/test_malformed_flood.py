"""10,000 malformed payloads on every key a service reads, through real Zenoh: no traceback, a handful of
WARNING lines, and the service does its job straight after (aura.lab.fakes.malformed makes the payloads)."""

import json
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from aura.common.bus import Inbox, open_bus
from aura.common.schemas import Anomaly, Characterisation, Control, Diagnosis, SearchQuery, SearchResult, decode
from aura.lab.fakes.malformed import extreme, flood, malformed, targets, valid

pytestmark = [pytest.mark.integration, pytest.mark.slow]
PER_KEY = int(os.environ.get("AURA_FLOOD_PER_KEY", "10000"))
COMMANDS = {
    "memory": lambda tmp: ["memory", "--data-dir", str(tmp / "mem")],
    "agent_b": lambda tmp: ["agent-b", "--state-dir", str(tmp / "state")],
    "agent_a": lambda tmp: ["agent-a"],
    "detector": lambda tmp: ["detector"],
    "twin": lambda tmp: ["twin"],
}


@pytest.mark.parametrize("service", list(COMMANDS))
def test_a_flood_of_malformed_payloads_is_one_warning_per_kind_and_costs_nothing(
    service: str, tmp_path: Path, free_port: Any, bus_root: str, peer: Any, aura: Any, wait_serving: Any,
    wait_for: Callable[..., None],
) -> None:
    port, log = free_port(), tmp_path / f"{service}.log"
    env = {"AURA_BUS__ROOT": bus_root, "AURA_AGENT_B__PLOTS": "false"}
    command = [*COMMANDS[service](tmp_path), "--listen", f"tcp/127.0.0.1:{port}", "--log-level", "INFO"]
    with aura(command, env=env, log=log, clean=False) as proc, open_bus(peer(bus_root, port), "operator") as bus:
        wait_serving(bus, proc, log, service)
        time.sleep(0.5)  # the token comes before the subscribers: let them be declared
        inbox = Inbox()
        bus.subscribe(bus.keys.dialog_agent("*"), inbox, tag="agent")
        bus.subscribe(bus.keys.characterisation, inbox, tag="characterisation")
        started = time.monotonic()
        sent = 0
        for seed, (key, schema) in enumerate(targets(bus.keys)[service]):
            sent += flood(bus.session, key, malformed(schema, PER_KEY, seed))
            if schema in (Diagnosis, Characterisation, Anomaly):
                sent += flood(bus.session, key, extreme(schema, 30, seed))  # valid, with NaN and long ids
        flooded = time.monotonic() - started

        # Then the service's own work: answered within seconds of the flood, so the backlog did not pile up.
        def does_its_job() -> bool:
            assert proc.poll() is None, log.read_text()[-3000:]
            if service == "memory":
                answers = bus.ask(bus.keys.memory_search, SearchQuery(text="thruster"), timeout=1.0)
                return any(decode(a, SearchResult).error is None for a in answers)
            if service in ("agent_a", "agent_b"):
                tag = "agent" if service == "agent_b" else "characterisation"
                probe: Any = valid(Characterisation) if service == "agent_b" else valid(Anomaly)
                if service == "agent_b":
                    probe.anomaly.id = "probe"
                else:
                    probe.id = "probe"
                bus.put(bus.keys.characterisation if service == "agent_b" else bus.keys.anomaly, probe)
                return any(m.tag == tag for m in inbox.drain())
            if service == "detector":
                bus.put(bus.keys.detector_control, Control(command="nominal", nominal=True))
                return "nominal running on" in log.read_text()
            return True

        drained_at = time.monotonic()
        wait_for(does_its_job, f"{service} doing its job after the flood", deadline=60.0, poll=0.5)
        drain = time.monotonic() - drained_at
        assert proc.poll() is None
    text = log.read_text()
    warnings = [line for line in text.splitlines() if " WARNING " in line]
    figures = {"service": service, "sent": sent, "flood_s": round(flooded, 1), "drain_s": round(drain, 1),
               "tracebacks": text.count("Traceback"), "warnings": len(warnings)}
    print(json.dumps(figures))
    assert figures["tracebacks"] == 0, text[-3000:]
    assert len(warnings) <= 20, "\n".join(warnings[:40])
    assert drain < 15.0
