"""The cues read from an anomaly's telemetry window, kept with its case.

Memory stores a case without the anomaly's raw windows (they stay in the session archive), and the cues read
from them (`WINDOW_CUES`: a compass STATUSTEXT, a thruster's line, a heading off the gyro, lift against the
outputs) would read 0 on every stored case. So distillation reads them from the whole anomaly and the case
carries them under ``KEY``; what reads a stored case (the cause models' fit) takes them from there. A case from an
older version, or one whose anomaly had no window, carries none and reads as before.
"""

import math
from collections.abc import Mapping
from typing import Any

from aura.common.schemas import Anomaly
from aura.reasoning.clues import WINDOW_CUES, cues

KEY = "window_cues"


def read_window(anomaly: Anomaly) -> dict[str, float] | None:
    """The window cues of ``anomaly`` (finite ones only), or None when it carries no window to read them from."""
    if not anomaly.window_real:
        return None
    found = cues(anomaly)
    return {k: float(found[k]) for k in sorted(WINDOW_CUES) if math.isfinite(found[k])}


def stored_window(payload: Mapping[str, Any]) -> tuple[dict[str, float] | None, list[str]]:
    """A stored case's window cues (None when it carries none it can read), and what was left out of them and why."""
    raw = payload.get(KEY)
    cid = str(payload.get("case_id", "?"))
    if raw is None:
        return None, []
    if not isinstance(raw, Mapping):
        return None, [f"case {cid}: its {KEY} are not a table ({type(raw).__name__}), left out"]
    kept: dict[str, float] = {}
    problems: list[str] = []
    for name, value in raw.items():
        if name not in WINDOW_CUES:
            problems.append(f"case {cid}: {KEY}[{name!r}] is no window cue, left out")
        elif isinstance(value, bool) or not isinstance(value, (int, float)):
            problems.append(f"case {cid}: {KEY}[{name!r}] is not a number, left out")
        elif not (math.isfinite(value) and 0.0 <= value <= 1.0):
            problems.append(f"case {cid}: {KEY}[{name!r}] = {value!r} is not a cue in [0, 1], left out")
        else:
            kept[name] = float(value)
    return kept or None, problems  # none kept: compared and learned as a case without them


def case_cues(anomaly: Anomaly, payload: Mapping[str, Any]) -> tuple[dict[str, float], list[str]]:
    """The cues of a stored case: those of its stored ``anomaly`` with the window cues its payload kept."""
    found = cues(anomaly)
    window, problems = stored_window(payload)
    return {**found, **(window or {})}, problems
