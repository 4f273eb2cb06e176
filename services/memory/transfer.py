"""Cases as JSON Lines, for `aura memory export` and `import`: {"id": ..., "payload": ...} per line.

Vectors are not exported: they are derived from the payload (the signature from the anomaly's numbers,
the dense embedding from the lesson), so an export is independent of the embedding model and an
export -> import -> export round trip gives the same file.
"""

import json
from typing import Any

from aura.common.schemas import PayloadError
from aura.services.memory.distill import Case, case_from_payload


def export_line(point_id: str, payload: dict[str, Any]) -> str:
    return json.dumps({"id": point_id, "payload": payload}, sort_keys=True, ensure_ascii=False)


def read_cases(text: str) -> tuple[list[Case], list[str]]:
    """The cases in ``text``, and for each line that is not one, ``"<line>: <why>"``."""
    cases: list[Case] = []
    problems: list[str] = []
    for number, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        try:
            record = json.loads(line)
            payload = record["payload"]
            if not isinstance(payload, dict) or record["id"] != payload.get("case_id"):
                raise ValueError("the id does not match the payload's case_id")
            case = case_from_payload(payload)
        except (json.JSONDecodeError, KeyError, TypeError, ValueError, PayloadError) as exc:
            problems.append(f"{number}: not a case ({type(exc).__name__}: {exc})")
            continue
        cases.append(case)
    return cases, problems
