"""Every anomaly the detector publishes ends in a dialog session, under a burst of full-sized anomalies.

Real Agent A and Agent B processes on loopback; the test's peer publishes as the detector, 60 anomalies of four
kinds of fault (each with raw windows, about 130 kB before compression) as fast as it can, then reads which
anomaly each agent turn brings into its session (DialogTurn.anomalies). None may be missing.
"""

import random
from pathlib import Path
from typing import Any

import msgspec
import pytest

from aura.common.bus import Inbox, open_bus
from aura.common.channels import CHANNELS
from aura.common.config import BusConfig
from aura.common.schemas import Anomaly, DialogTurn, Reading, Telemetry, decode, encode
from aura.lab.fakes.examples import anomaly_for

pytestmark = [pytest.mark.integration, pytest.mark.slow]
LABELS = ("tether_snag", "thruster_failure", "water_current", "buoyancy_loss")
COUNT = 60


def with_windows(anomaly: Anomaly, rng: random.Random) -> Anomaly:
    """The anomaly with raw windows the size the detector's are (32 samples each side, every channel), steady: the
    cues read from a window say nothing (noise windows read as a thrust line or a stepped climb at random)."""
    steady = {name: rng.gauss(0.0, 1.0) for name in CHANNELS}

    def sample(t: float, source: str) -> Telemetry:
        values = {name: Reading(value=steady[name], msg=c.mavlink_msg, field=c.field, unit=c.unit, age=0.01)
                  for name, c in CHANNELS.items()}
        return Telemetry(t=t, source=source, mode="ALT_HOLD", armed=True, values=values)  # type: ignore[arg-type]

    times = [anomaly.onset_t - 1.0 + 0.1 * i for i in range(32)]
    return msgspec.structs.replace(anomaly, window_real=[sample(t, "real") for t in times],
                                   window_twin=[sample(t, "twin") for t in times])


def test_a_burst_of_anomalies_each_ends_in_a_session(tmp_path: Path, free_port: Any, bus_root: str, aura: Any,
                                                     wait_serving: Any, wait_for: Any) -> None:
    rng = random.Random(5)
    anomalies = [with_windows(anomaly_for(LABELS[i % 4], rng, anomaly_id=f"burst-{i:03d}", t=100.0 + i), rng)
                 for i in range(COUNT)]
    assert len(encode(anomalies[0])) > 100_000
    port = free_port()
    connect = ["--connect", f"tcp/127.0.0.1:{port}"]
    env = {"AURA_BUS__ROOT": bus_root, "AURA_AGENT_B__PLOTS": "false"}
    with open_bus(BusConfig(listen=[f"tcp/127.0.0.1:{port}"], root=bus_root), "detector") as bus:
        inbox = Inbox()
        bus.subscribe(bus.keys.dialog_agent("*"), inbox, tag="turn")
        with aura(["agent-a", *connect], env=env, log=tmp_path / "agent_a.log") as a, \
                aura(["agent-b", *connect, "--state-dir", str(tmp_path / "state")], env=env,
                     log=tmp_path / "agent_b.log") as b:
            wait_serving(bus, a, tmp_path / "agent_a.log", "agent_a")
            wait_serving(bus, b, tmp_path / "agent_b.log", "agent_b")
            for anomaly in anomalies:
                anomaly.seq = bus.next_seq()
                bus.put(bus.keys.anomaly, anomaly)
            held_by: dict[str, set[str]] = {}  # anomaly -> the sessions that brought it in

            def all_in() -> bool:
                while (m := inbox.get(timeout=0)) is not None:
                    turn = decode(m.payload, DialogTurn)
                    for anomaly_id in turn.anomalies:
                        held_by.setdefault(anomaly_id, set()).add(turn.session)
                return set(held_by) >= {a.id for a in anomalies}

            wait_for(all_in, "every anomaly in a session", deadline=120.0)
    assert bus.misses.total == 0
    assert all(len(held) == 1 for held in held_by.values())  # one session each
    # a current may join a snag's session (their signatures are alike), but a dead thruster's yaw and a lost
    # buoyancy's sink never share one
    kinds = {label: held_by[f"burst-{i:03d}"] for i, label in enumerate(LABELS)}
    assert kinds["thruster_failure"] != kinds["buoyancy_loss"]
    log = (tmp_path / "agent_a.log").read_text() + (tmp_path / "agent_b.log").read_text()
    assert "Traceback" not in log
