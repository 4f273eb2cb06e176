"""A concluded, stored session is kept in memory without its raw windows; the file on disk keeps them."""

import random
from pathlib import Path

from aura.common.schemas import DiagnosisAck, DialogTurn, Reading, Telemetry, TracePoint
from aura.common.taxonomy import load_taxonomy
from aura.lab.fakes.examples import characterisation_for
from aura.services.agent_b.backend import RulesReasoner
from aura.services.agent_b.dialog import Dialogs
from aura.services.agent_b.store import FileStore


def _with_windows(seed: int) -> object:
    rng = random.Random(seed)
    c = characterisation_for("tether_snag", load_taxonomy(), seed=seed, anomaly_id=f"a{seed}", t=100.0 + 300 * seed)
    window = [Telemetry(t=c.t + 0.1 * k, values={n: Reading(value=rng.gauss(0, 1), msg="ATTITUDE", field=n, unit="rad")
                                                 for n in ("roll", "pitch", "yaw", "depth")}) for k in range(32)]
    c.anomaly.window_real = window
    c.anomaly.window_twin = window
    c.anomaly.trace = [TracePoint(t=c.t + 0.05 * j, md2=1.0 + j) for j in range(100)]
    return c


def _false_alarm(dialogs: Dialogs, seed: int) -> str:
    [turn] = dialogs.on_characterisation(_with_windows(seed)).turns  # type: ignore[arg-type]
    dialogs.on_operator(DialogTurn(session=turn.session, turn=turn.turn + 1, who="operator", kind="false_alarm"))
    return turn.session


def test_a_stored_session_loses_its_raw_windows_in_memory_not_on_disk(tmp_path: Path) -> None:
    dialogs = Dialogs(load_taxonomy(), RulesReasoner(), lambda _t, _k: [], FileStore(tmp_path))
    sid = _false_alarm(dialogs, 1)
    held = dialogs.sessions[sid]
    assert held.characterisations[0].anomaly.window_real  # not stored yet: kept whole, it may be sent again
    assert dialogs.unacked()[0].anomaly.window_twin
    assert dialogs.on_ack(DiagnosisAck(session=sid, stored=True))
    held = dialogs.sessions[sid]
    anomaly = held.characterisations[0].anomaly
    assert not anomaly.window_real and not anomaly.window_twin and not anomaly.trace
    assert held.diagnosis is not None and not held.diagnosis.anomaly.window_real
    assert anomaly.signature and held.transcript  # what the agent still answers from stays
    [on_disk] = FileStore(tmp_path).load_all()
    assert len(on_disk.characterisations[0].anomaly.window_real) == 32
    # the same anomaly heard again (a cache replayed) still opens nothing
    assert not dialogs.on_characterisation(_with_windows(1)).turns  # type: ignore[arg-type]
    assert len(dialogs.history(sid)) == len(on_disk.transcript)


def test_a_restarted_agent_loads_stored_sessions_without_their_windows(tmp_path: Path) -> None:
    first = Dialogs(load_taxonomy(), RulesReasoner(), lambda _t, _k: [], FileStore(tmp_path))
    stored, pending = _false_alarm(first, 1), _false_alarm(first, 2)
    first.on_ack(DiagnosisAck(session=stored, stored=True))
    again = Dialogs(load_taxonomy(), RulesReasoner(), lambda _t, _k: [], FileStore(tmp_path))
    assert not again.sessions[stored].characterisations[0].anomaly.window_real
    [unacked] = again.unacked()  # still to be sent to memory, so still whole
    assert unacked.session == pending and len(unacked.anomaly.window_real) == 32
