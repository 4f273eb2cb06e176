"""What agent_b keeps in memory of a session that is over: enough to answer for it, not its raw windows.

A concluded session whose diagnosis memory has stored is never written again, and nothing reads its anomalies'
raw samples any more (the file on disk keeps them). Each anomaly carries about a hundred raw telemetry samples
and its MD² trace, about 0.3 MB of Python objects: kept for every session, they grew agent_b's memory without
bound over a long dive (0.8 MB of resident memory per false alarm, measured). What stays is what the agent
still answers from: the transcript (history queries), the anomaly ids (an anomaly heard again opens nothing),
the signature and the confirmed cause.
"""

from typing import TYPE_CHECKING

import msgspec

from aura.common.schemas import Anomaly

if TYPE_CHECKING:  # dialog.py calls this module: the type only, no import cycle
    from aura.services.agent_b.dialog import Session


def _without_windows(anomaly: Anomaly) -> Anomaly:
    return msgspec.structs.replace(anomaly, window_real=[], window_twin=[], trace=[])


def settled(session: "Session") -> "Session":
    """``session`` without its anomalies' raw windows and MD² traces, if it is over and stored; else itself."""
    if session.is_open or not session.acked:
        return session
    characterisations = [msgspec.structs.replace(c, anomaly=_without_windows(c.anomaly))
                         for c in session.characterisations]
    diagnosis = session.diagnosis
    if diagnosis is not None:
        diagnosis = msgspec.structs.replace(diagnosis, anomaly=_without_windows(diagnosis.anomaly))
    return msgspec.structs.replace(session, characterisations=characterisations, diagnosis=diagnosis)
