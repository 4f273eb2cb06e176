"""Every Zenoh key expression AURA uses, defined once.

The root (``aura`` by default) is configurable so that one bus can carry a fleet: one root per vehicle.
"""

import re
from dataclasses import dataclass

SERVICES = ("telemetry", "twin", "detector", "agent_a", "agent_b", "memory", "operator", "console", "gcs_bridge")


def session_id(vehicle: str, anomaly_id: str) -> str:
    """The dialog session an anomaly opens: one Zenoh key chunk, no '/', '*', '$', '?', '#'."""
    raw = anomaly_id if anomaly_id.startswith(f"{vehicle}-") else f"{vehicle}-{anomaly_id}"
    clean = re.sub(r"[^A-Za-z0-9_.-]+", "_", raw).strip("_") or "session"
    return clean[:200]


@dataclass(frozen=True)
class Keys:
    root: str = "aura"

    @property
    def telemetry_real(self) -> str:
        return f"{self.root}/telemetry/real"

    @property
    def telemetry_twin(self) -> str:
        return f"{self.root}/telemetry/twin"

    @property
    def anomaly(self) -> str:
        return f"{self.root}/anomaly"

    @property
    def characterisation(self) -> str:
        return f"{self.root}/characterisation"

    def dialog_agent(self, session: str) -> str:
        return f"{self.root}/dialog/{session}/agent"

    def dialog_operator(self, session: str) -> str:
        return f"{self.root}/dialog/{session}/operator"

    @property
    def dialog_all(self) -> str:
        return f"{self.root}/dialog/**"

    @property
    def dialog_operator_all(self) -> str:
        return f"{self.root}/dialog/*/operator"

    def dialog_history(self, session: str) -> str:
        """agent_b's queryable: every turn of a session so far, one aura.dialog/1 reply per turn."""
        return f"{self.root}/dialog/{session}/history"

    @property
    def dialog_history_all(self) -> str:
        return f"{self.root}/dialog/*/history"

    @property
    def diagnosis(self) -> str:
        return f"{self.root}/diagnosis"

    def diagnosis_ack(self, session: str) -> str:
        return f"{self.root}/diagnosis/ack/{session}"

    @property
    def diagnosis_ack_all(self) -> str:
        return f"{self.root}/diagnosis/ack/*"

    @property
    def detector_control(self) -> str:
        return f"{self.root}/detector/control"

    @property
    def memory_search(self) -> str:
        return f"{self.root}/memory/search"

    @property
    def knowledge_search(self) -> str:
        return f"{self.root}/knowledge/search"

    @property
    def events(self) -> tuple[str, ...]:
        """The keys whose samples are events, each published once and never to be lost (aura.common.delivery)."""
        return (self.anomaly, self.characterisation, self.dialog_agent("*"), self.dialog_operator("*"),
                self.diagnosis, self.diagnosis_ack_all, self.detector_control)

    def health(self, service: str) -> str:
        if service not in SERVICES:
            raise ValueError(f"unknown service {service!r}; known: {', '.join(SERVICES)}")
        return f"{self.root}/health/{service}"

    @property
    def health_all(self) -> str:
        return f"{self.root}/health/*"

    @property
    def everything(self) -> str:
        return f"{self.root}/**"

    def session_of(self, key: str) -> str | None:
        """The session id inside a dialog or acknowledgement key, or None for any other key."""
        if not key.startswith(f"{self.root}/"):
            return None  # another root: another vehicle's key
        rest = key[len(self.root) + 1:].split("/")
        if len(rest) == 3 and rest[0] == "dialog":
            return rest[1]
        if len(rest) == 3 and rest[:2] == ["diagnosis", "ack"]:
            return rest[2]
        return None
