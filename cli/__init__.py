"""AURA: collaborative anomaly diagnosis for BlueROV2 / ArduSub."""

__version__ = "0.1.0"
