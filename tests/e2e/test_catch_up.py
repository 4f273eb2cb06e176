"""A service that was down when its input was published catches up when it comes back (aura.common.delivery).

Each test keeps the publisher's peer alive (the test's own bus, listening), kills the service with SIGKILL at
the moment its input is published, waits 1.6 s, starts it again, and expects the service's answer: Agent B opens
the session, Agent A characterises the anomaly, memory stores and acknowledges the diagnosis, and the detector
applies the operator's nominal mark, each from the publisher's cache alone (nothing is published again).
"""

import os
import signal
import time
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, contextmanager
from pathlib import Path
from subprocess import Popen
from typing import Any

import pytest

from aura.common.bus import Bus, Inbox, open_bus
from aura.common.config import BusConfig
from aura.common.schemas import Characterisation, Control, Diagnosis, DiagnosisAck, DialogTurn, RootCause, decode
from aura.common.taxonomy import load_taxonomy
from aura.lab.fakes.examples import characterisation_for
from aura.lab.fakes.samples import build
from aura.services.agent_b.dialog import session_id

pytestmark = [pytest.mark.integration, pytest.mark.slow]
DOWN_S = 1.6  # how long the service stays dead, as in the test
HEALTH_NAMES = {"agent-a": "agent_a", "agent-b": "agent_b"}


@contextmanager
def hub(port: int, root: str, service: str) -> Iterator[Bus]:
    with open_bus(BusConfig(listen=[f"tcp/127.0.0.1:{port}"], root=root), service) as bus:
        yield bus


def killed(proc: "Popen[bytes]") -> None:
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=10.0)


def first(inbox: Inbox, tag: str, kind: type[Any], wait_for: Callable[..., None], what: str,
          match: Callable[[Any], bool] = lambda _p: True) -> Any:
    found: list[Any] = []

    def arrived() -> bool:
        while (m := inbox.get(timeout=0)) is not None:
            if m.tag == tag and match(payload := decode(m.payload, kind)):
                found.append(payload)
        return bool(found)

    wait_for(arrived, what, deadline=60.0)
    return found[0]


Aura = Callable[..., AbstractContextManager["Popen[bytes]"]]


def down_when_published(aura: Aura, service: list[str], bus: Bus, *, env: dict[str, str], log: Path,
                        wait_serving: Any, key: str, payload: Any) -> None:
    """Start the service, kill it with SIGKILL, publish its input while it is dead, and let 1.6 s pass."""
    with aura(service, env=env, log=log) as proc:
        wait_serving(bus, proc, log, HEALTH_NAMES.get(service[0], service[0]))
        killed(proc)
    bus.put(key, payload)  # nobody hears it now
    time.sleep(DOWN_S)


def test_agent_b_killed_at_the_characterisation_opens_the_session_on_restart(
        tmp_path: Path, free_port: Any, bus_root: str, aura: Aura, wait_serving: Any, wait_for: Any) -> None:
    port = free_port()
    args = ["agent-b", "--connect", f"tcp/127.0.0.1:{port}", "--state-dir", str(tmp_path / "state")]
    env = {"AURA_BUS__ROOT": bus_root, "AURA_AGENT_B__PLOTS": "false"}
    log = tmp_path / "agent_b.log"
    c = characterisation_for("tether_snag", load_taxonomy(), seed=7)
    with hub(port, bus_root, "agent_a") as bus:
        inbox = Inbox()
        bus.subscribe(bus.keys.dialog_agent("*"), inbox, tag="turn")
        down_when_published(aura, args, bus, env=env, log=log, wait_serving=wait_serving, key=bus.keys.characterisation,
                            payload=c)
        with aura(args, env=env, log=log) as proc:
            wait_serving(bus, proc, log, "agent_b")
            turn = first(inbox, "turn", DialogTurn, wait_for, "the session's opening turn")
    assert turn.session == session_id(c.vehicle, c.anomaly.id)
    assert c.anomaly.id in turn.text


def test_agent_a_killed_at_the_anomaly_characterises_it_on_restart(
        tmp_path: Path, free_port: Any, bus_root: str, aura: Aura, wait_serving: Any, wait_for: Any) -> None:
    port = free_port()
    args = ["agent-a", "--connect", f"tcp/127.0.0.1:{port}"]
    env = {"AURA_BUS__ROOT": bus_root}
    log = tmp_path / "agent_a.log"
    anomaly = build([("servo3", 1500.0, 1700.0, 1.0)], anomaly_id="a-caught-up")
    with hub(port, bus_root, "detector") as bus:
        inbox = Inbox()
        bus.subscribe(bus.keys.characterisation, inbox, tag="c")
        down_when_published(aura, args, bus, env=env, log=log, wait_serving=wait_serving, key=bus.keys.anomaly,
                            payload=anomaly)
        with aura(args, env=env, log=log) as proc:
            wait_serving(bus, proc, log, "agent_a")
            c = first(inbox, "c", Characterisation, wait_for, "the characterisation")
    assert c.anomaly.id == "a-caught-up"


def test_memory_killed_at_the_diagnosis_stores_it_on_restart(
        tmp_path: Path, free_port: Any, bus_root: str, aura: Aura, wait_serving: Any, wait_for: Any) -> None:
    port = free_port()
    args = ["memory", "--connect", f"tcp/127.0.0.1:{port}", "--data-dir", str(tmp_path / "memory")]
    env = {"AURA_BUS__ROOT": bus_root}
    log = tmp_path / "memory.log"
    c = characterisation_for("tether_snag", load_taxonomy(), seed=3)
    diagnosis = Diagnosis(session="rov1-caught-up", anomaly=c.anomaly, turns=1, t=c.t,
                          root_cause=RootCause(label="tether_snag", text="Tether snag"),
                          corrected_characterisation="The tether was caught.")
    with hub(port, bus_root, "agent_b") as bus:
        inbox = Inbox()
        bus.subscribe(bus.keys.diagnosis_ack_all, inbox, tag="ack")
        down_when_published(aura, args, bus, env=env, log=log, wait_serving=wait_serving, key=bus.keys.diagnosis,
                            payload=diagnosis)
        with aura(args, env=env, log=log) as proc:
            wait_serving(bus, proc, log, "memory")
            ack = first(inbox, "ack", DiagnosisAck, wait_for, "memory's acknowledgement")
    assert ack.session == "rov1-caught-up" and ack.stored


def test_the_detector_killed_at_a_nominal_mark_applies_it_on_restart(
        tmp_path: Path, free_port: Any, bus_root: str, aura: Aura, wait_serving: Any, wait_for: Any) -> None:
    port = free_port()
    args = ["detector", "--connect", f"tcp/127.0.0.1:{port}"]
    env = {"AURA_BUS__ROOT": bus_root}
    log = tmp_path / "detector.log"
    with hub(port, bus_root, "operator") as bus:
        mark = Control(command="nominal", nominal=True, by="operator")
        down_when_published(aura, args, bus, env=env, log=log, wait_serving=wait_serving,
                            key=bus.keys.detector_control, payload=mark)
        heard = log.read_text().count("nominal running on")
        with aura(args, env=env, log=log) as proc:
            wait_serving(bus, proc, log, "detector")
            wait_for(lambda: log.read_text().count("nominal running on") > heard, "the detector's nominal mark",
                     deadline=60.0)
