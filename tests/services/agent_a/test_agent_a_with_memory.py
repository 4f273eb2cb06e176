"""The learning loop at Agent A's end, with the real memory service: first a transcription, then, once an
operator-confirmed diagnosis is stored, a characterisation that names the cause and cites the case."""

import functools
from pathlib import Path
from typing import Any

import pytest

from aura.common.bus import Inbox, open_bus
from aura.common.schemas import Anomaly, Characterisation, Diagnosis, DiagnosisAck, RootCause, decode
from aura.lab.fakes.samples import TYPICAL, build

pytestmark = pytest.mark.integration

DEADLINE = 40.0  # generous on a shared machine; nothing is asserted about speed


def test_a_confirmed_case_makes_the_next_characterisation_specific(
    tmp_path: Path, free_port: Any, bus_root: str, peer: Any, aura: Any, wait_for: Any,
) -> None:
    a_port, m_port, root = free_port(), free_port(), bus_root
    wait_for = functools.partial(wait_for, deadline=DEADLINE, poll=0.1)
    agent_args = ["agent-a", "--listen", f"tcp/127.0.0.1:{a_port}", "--connect", f"tcp/127.0.0.1:{m_port}"]
    memory_args = ["memory", "--data-dir", str(tmp_path / "memory"), "--listen", f"tcp/127.0.0.1:{m_port}",
                   "--connect", f"tcp/127.0.0.1:{a_port}"]

    # What the case changes is the point here, not the search's deadline (its own tests): a loaded machine answers
    # the first search slower than the vehicle's 0.5 s.
    env = {"AURA_BUS__ROOT": root, "AURA_AGENT_A__SEARCH_TIMEOUT_S": "10"}

    def process(args: list[str], log: Path) -> Any:
        return aura([*args, "--log-level", "DEBUG"], env=env, log=log, clean=False)

    with process(memory_args, tmp_path / "memory.log") as memory, \
            process(agent_args, tmp_path / "agent_a.log") as agent, \
            open_bus(peer(root, a_port, m_port), "agent_b") as bus:
        inbox = Inbox()
        bus.subscribe(bus.keys.characterisation, inbox, tag="out")
        bus.subscribe(bus.keys.diagnosis_ack_all, inbox, tag="ack")

        def up() -> bool:
            for name, proc in (("memory", memory), ("agent_a", agent)):
                if proc.poll() is not None:
                    pytest.fail(f"{name} exited: {(tmp_path / f'{name}.log').read_text()[-3000:]}")
            return {"memory", "agent_a"} <= bus.alive(timeout=0.5)

        wait_for(up, "memory's and agent_a's liveliness tokens")
        got: dict[str, Characterisation] = {}
        acks: list[DiagnosisAck] = []

        def drain() -> None:
            while (m := inbox.get(timeout=0)) is not None:
                if m.tag == "out":
                    c = decode(m.payload, Characterisation)
                    got[c.anomaly.id] = c
                else:
                    acks.append(decode(m.payload, DiagnosisAck))

        def characterised(anomaly: Anomaly) -> Characterisation:
            wait_for(lambda: anomaly.id in got, f"the characterisation of {anomaly.id}",
                     every=lambda: (drain(), None if anomaly.id in got else bus.put(bus.keys.anomaly, anomaly)))
            return got[anomaly.id]

        first = characterised(build(TYPICAL["magnetic_interference"], anomaly_id="first"))
        assert first.retrieved == [] and first.suspected is not None  # from the taxonomy's pattern alone
        assert "no validated case yet" in first.text

        confirmed = Diagnosis(session="rov1-first", anomaly=first.anomaly, turns=4,
                              root_cause=RootCause(label="magnetic_interference", text="the pier's steel piles"),
                              corrected_characterisation="Heading jumped with no yaw rate: steel nearby.")
        wait_for(lambda: any(a.session == "rov1-first" and a.stored for a in acks), "memory's acknowledgement",
                 every=lambda: (drain(), bus.put(bus.keys.diagnosis, confirmed)))

        second = characterised(build(TYPICAL["magnetic_interference"], anomaly_id="second", shares=False))
    assert second.retrieved, "memory returned the stored case"
    case = second.retrieved[0]
    assert case.label == "magnetic_interference" and case.score >= 0.6
    assert second.suspected is not None and second.suspected.label == "magnetic_interference"
    assert case.case_id in second.text and "previously validated instances" in second.text
    assert second.check == "compass_vs_visual"
    # the confirmed case adds certainty to what the pattern alone says of the same anomaly
    from aura import reasoning
    from aura.common.taxonomy import load_taxonomy

    alone = reasoning.belief_of(reasoning.rank(second.anomaly, load_taxonomy()))["magnetic_interference"]
    assert second.suspected.confidence > alone + 0.005
