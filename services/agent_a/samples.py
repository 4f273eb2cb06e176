"""Sample anomalies, as the detector writes them, built from a few (channel, expected, observed, share) rows.

Used by the bench and the tests: one typical anomaly per fault, shaped as the taxonomy's patterns say.
"""

import math

from aura.common.channels import channel
from aura.common.schemas import Anomaly, SignatureEntry, StatusText, Telemetry

Row = tuple[str, float, float, float]  # channel, expected (SI), observed (SI), share of MD²


def entry(name: str, expected: float, observed: float) -> SignatureEntry:
    ch = channel(name)
    e, o = ch.as_mavlink(expected), ch.as_mavlink(observed)
    dev = (o - e + 180.0) % 360.0 - 180.0 if name == "heading" else o - e
    return SignatureEntry(channel=name, mavlink_msg=ch.mavlink_msg, field=ch.field, unit=ch.mavlink_unit,
                          expected=e, observed=o, deviation=dev)


def build(rows: list[Row], *, anomaly_id: str = "a-1", vehicle: str = "rov1", statustext: str | None = None,
          shares: bool = True) -> Anomaly:
    window = []
    if statustext:
        window = [Telemetry(t=10.0, statustext=[StatusText(t=10.0, severity=4, text=statustext)])]
    total = sum(r[3] for r in rows) or 1.0
    return Anomaly(
        vehicle=vehicle, t=12.0, id=anomaly_id, onset_t=10.0, detected_t=12.0, md2=40.0, threshold=20.0, dof=12,
        p_value=1e-4, contributions={r[0]: r[3] / total for r in rows} if shares else {},
        signature=[entry(r[0], r[1], r[2]) for r in rows], mode="STABILIZE", frame="vectored",
        window_real=window,
    )


DEG = math.pi / 180.0

# One typical anomaly per fault, shaped as the taxonomy's patterns describe them.
TYPICAL: dict[str, list[Row]] = {
    "magnetic_interference": [("heading", 2 * DEG, 35 * DEG, 0.6), ("yaw", 2 * DEG, 35 * DEG, 0.3),
                              ("yaw_rate", 0.0, 0.01, 0.01), ("servo1", 1500, 1530, 0.04)],
    "thruster_failure": [("servo3", 1600, 1880, 0.5), ("servo1", 1600, 1620, 0.05), ("yaw_rate", 0.0, 0.35, 0.3),
                         ("heading", 10 * DEG, 25 * DEG, 0.1)],
    "thruster_degradation": [("servo2", 1600, 1700, 0.5), ("servo1", 1600, 1610, 0.02),
                             ("yaw_rate", 0.0, 0.15, 0.3), ("heading", 10 * DEG, 16 * DEG, 0.1)],
    "buoyancy_loss": [("depth", 5.0, 5.6, 0.4), ("climb", 0.0, -0.2, 0.2), ("servo5", 1500, 1580, 0.15),
                      ("servo6", 1500, 1585, 0.15)],
    "depth_sensor_drift": [("depth", 5.0, 4.4, 0.6), ("climb", 0.0, 0.15, 0.3), ("servo5", 1500, 1530, 0.05),
                           ("servo6", 1500, 1530, 0.05)],
    "payload_shift": [("roll", 0.0, 10 * DEG, 0.5), ("servo5", 1500, 1570, 0.2), ("servo6", 1500, 1430, 0.2)],
    "water_current": [("vn", 0.0, 0.25, 0.45), ("ve", 0.0, 0.1, 0.2), ("groundspeed", 0.0, 0.27, 0.3)],
    "entanglement_drag": [("groundspeed", 1.0, 0.55, 0.6), ("vn", 1.0, 0.55, 0.3), ("yaw_rate", 0.2, 0.12, 0.1)],
    "tether_snag": [("vn", 0.5, 0.1, 0.3), ("servo1", 1650, 1750, 0.15), ("servo2", 1650, 1745, 0.15),
                    ("servo3", 1650, 1740, 0.15), ("servo4", 1650, 1748, 0.15), ("groundspeed", 0.5, 0.1, 0.1)],
}

