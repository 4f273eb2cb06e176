"""A picture of an anomaly, for the pilot who would rather look than read.

One PNG per session: the channels that carry most of MD² (real against twin) and MD² against the
threshold, around onset. Rendered off-screen with matplotlib's Agg backend.
"""

import gc
import importlib.util
from pathlib import Path

from aura.common import heap
from aura.common.schemas import Anomaly

# Pictures are an extra: an edge computer runs without matplotlib.
MISSING = "no pictures: matplotlib is not installed (pip install 'aura-rov[plots]' adds it)"


class PlotsUnavailableError(RuntimeError):
    """Raised in place of a picture when matplotlib is not installed; its message says how to add it."""


def available() -> bool:
    return importlib.util.find_spec("matplotlib") is not None

# The channels drawn: those with the largest shares of MD², at most this many.
MAX_CHANNELS = 4


def top_channels(anomaly: Anomaly, limit: int = MAX_CHANNELS) -> list[str]:
    ranked = sorted(anomaly.contributions.items(), key=lambda item: item[1], reverse=True)
    return [name for name, _ in ranked[:limit]]


def trace_threshold(anomaly: Anomaly) -> float | None:
    """The threshold the MD² trace (always the residual test's) is drawn against: the event's own when the
    residual raised it; none when the hold test did, whose MD² and threshold are on another scale."""
    return anomaly.threshold if anomaly.test == "residual" else None


def render_anomaly(anomaly: Anomaly, path: Path) -> Path:
    """Write the anomaly's residual picture to ``path`` (PNG) and return it; without matplotlib, raise
    PlotsUnavailableError."""
    if not available():
        raise PlotsUnavailableError(MISSING)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    channels = top_channels(anomaly)
    rows = len(channels) + 1
    figure, axes = plt.subplots(rows, 1, figsize=(8, 1.8 * rows), sharex=True, squeeze=False)
    for axis, channel in zip(axes[:, 0], channels, strict=False):
        for samples, style, label in ((anomaly.window_real, "-", "vehicle"), (anomaly.window_twin, "--", "twin")):
            points = [(s.t, s.values[channel].value) for s in samples if channel in s.values]
            if points:
                axis.plot([p[0] for p in points], [p[1] for p in points], style, label=label)
        unit = next((s.values[channel].unit for s in anomaly.window_real if channel in s.values), "")
        share = anomaly.contributions.get(channel, 0.0)
        axis.set_ylabel(f"{channel}\n[{unit}]", fontsize=8)
        axis.set_title(f"{channel}: {share:.0%} of MD²", fontsize=9, loc="left")
        axis.axvline(anomaly.onset_t, color="grey", linewidth=0.8)
        if axis.get_legend_handles_labels()[0]:
            axis.legend(fontsize=7, loc="upper left")
    md2_axis = axes[-1, 0]
    if anomaly.trace:
        md2_axis.semilogy([p.t for p in anomaly.trace], [max(p.md2, 1e-3) for p in anomaly.trace], label="MD²")
    threshold = trace_threshold(anomaly)
    if threshold is not None:
        md2_axis.axhline(threshold, color="red", linewidth=1.0, label="threshold")
    else:
        raised = f"raised by the {anomaly.test} test: its MD² {anomaly.md2:.0f} over {anomaly.threshold:.0f}"
        md2_axis.set_title(f"{raised}; the residual's MD² below", fontsize=9, loc="left")
    md2_axis.axvline(anomaly.onset_t, color="grey", linewidth=0.8, label="onset")
    md2_axis.set_xlabel("vehicle time [s]")
    md2_axis.set_ylabel("MD²")
    md2_axis.legend(fontsize=7, loc="upper left")
    figure.suptitle(f"anomaly {anomaly.id} ({anomaly.vehicle}, {anomaly.mode or 'mode unknown'})", fontsize=10)
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(path.name + ".partial")
    figure.savefig(partial, format="png", dpi=90)
    plt.close(figure)
    partial.replace(path)
    if heap.available():
        del figure, axes
        gc.collect()  # a figure is a web of reference cycles: freed only by the collector, and then trimmed
        heap.give_back()  # else the 2nd to 5th pictures grew the process by another 10 MB (measured)
    return path
