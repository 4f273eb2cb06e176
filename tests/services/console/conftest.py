"""Anomalies as the detector sends them, with the windows of vehicle and twin samples the console draws."""

import base64
import contextlib
import itertools
import json
import random
import shutil
import subprocess
import time
import urllib.request
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from websockets.sync.client import ClientConnection, connect

from aura.common.channels import CHANNELS
from aura.common.schemas import Anomaly, Reading, Telemetry, TracePoint
from aura.common.service import stop_process_group
from aura.lab.fakes.samples import TYPICAL, build, jittered

RATE = 10.0  # Hz, as the telemetry service samples
BEFORE, AFTER = 6.0, 3.0  # seconds of window before and after onset


def _sample(t: float, source: str, values: dict[str, float]) -> Telemetry:
    readings = {name: Reading(value=v, msg=CHANNELS[name].mavlink_msg, field=CHANNELS[name].field,
                              unit=CHANNELS[name].unit) for name, v in values.items()}
    return Telemetry(t=t, source=source, mode="STABILIZE", armed=True, values=readings)  # type: ignore[arg-type]


def windowed(label: str, seed: int, *, anomaly_id: str, vehicle: str = "rov1", t: float = 100.0) -> Anomaly:
    """The typical anomaly of a ``label`` fault, with its window: twin on the expected values, the vehicle
    leaving them for the observed ones from onset, a little sensor noise on both."""
    rng = random.Random(f"{label}:{seed}")
    rows = jittered(TYPICAL[label], rng, (0.8, 1.5), (0.7, 1.3))
    anomaly = build(rows, anomaly_id=anomaly_id, vehicle=vehicle, t=t)
    onset = anomaly.onset_t
    times = [onset - BEFORE + i / RATE for i in range(int((BEFORE + AFTER) * RATE))]
    real, twin, trace = [], [], []
    for s in times:
        k = min(1.0, max(0.0, (s - onset) / 1.0))  # the fault takes hold over a second
        noise = {ch: rng.gauss(0.0, 0.02 * (abs(o - e) or 1e-3)) for ch, e, o, _ in rows}
        twin.append(_sample(s, "twin", {ch: e + noise[ch] for ch, e, _, _ in rows}))
        real.append(_sample(s, "real", {ch: e + k * (o - e) + noise[ch] for ch, e, o, _ in rows}))
        trace.append(TracePoint(s, 3.0 + k * 60.0 + rng.uniform(0.0, 2.0)))
    return Anomaly(**{**{f: getattr(anomaly, f) for f in anomaly.__struct_fields__},
                      "window_real": real, "window_twin": twin, "trace": trace})


@pytest.fixture(scope="session")  # a pure function: any test may use it
def anomaly_with_window() -> Callable[..., Anomaly]:
    """anomaly_with_window(label, seed, anomaly_id=..., vehicle=..., t=...)."""
    return windowed


# --- a real browser ------------------------------------------------------------------------------------

CHROMIUM = ("chromium", "chromium-browser", "google-chrome")
# Chromium as root, offline: no sandbox (root has none), nothing fetched from the network, a profile of its own.
FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--remote-debugging-address=127.0.0.1", "--remote-debugging-port=0", "--window-size=1400,1200")


class Browser:
    """One headless Chromium page, driven over Chrome's DevTools protocol on its websocket."""

    def __init__(self, ws: ClientConnection) -> None:
        self.ws = ws
        self._ids = itertools.count(1)

    def send(self, method: str, **params: Any) -> dict[str, Any]:
        call = next(self._ids)
        self.ws.send(json.dumps({"id": call, "method": method, "params": params}))
        while True:
            message = json.loads(self.ws.recv(timeout=30.0))
            if message.get("id") == call:
                if "error" in message:
                    raise RuntimeError(f"{method}: {message['error']}")
                return message["result"]  # type: ignore[no-any-return]

    def eval(self, expression: str) -> Any:
        result = self.send("Runtime.evaluate", expression=expression, returnByValue=True, awaitPromise=True)
        if "exceptionDetails" in result:
            raise RuntimeError(f"{expression[:80]}: {result['exceptionDetails']}")
        return result["result"].get("value")

    def open(self, url: str) -> None:
        self.send("Page.enable")
        self.send("Page.navigate", url=url)
        end = time.monotonic() + 30.0
        while self.eval("document.readyState") != "complete":
            assert time.monotonic() < end, f"{url} never loaded"
            time.sleep(0.05)

    def click(self, selector: str) -> None:
        """A real click (mouse pressed and released) at the middle of the element."""
        box = self.eval(f"(() => {{ const e = document.querySelector({json.dumps(selector)}); if (!e) return null;"
                        " e.scrollIntoView({block: 'center'}); const r = e.getBoundingClientRect();"
                        " return [r.x + r.width / 2, r.y + r.height / 2]; })()")
        assert box is not None, f"nothing on the page matches {selector}"
        for kind in ("mousePressed", "mouseReleased"):
            self.send("Input.dispatchMouseEvent", type=kind, x=box[0], y=box[1], button="left", clickCount=1)

    def screenshot(self, path: Path) -> Path:
        shot = self.send("Page.captureScreenshot", format="png", captureBeyondViewport=True)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(base64.b64decode(shot["data"]))
        return path


def chromium_path() -> str | None:
    return next((found for name in CHROMIUM if (found := shutil.which(name))), None)


@pytest.fixture
def browser(tmp_path: Path) -> Iterator[Browser]:
    """A headless Chromium from the system's packages (CI installs Debian's); skipped where there is none."""
    exe = chromium_path()
    if exe is None:
        pytest.skip("no Chromium on this machine (apt-get install chromium): the browser test needs one")
    profile = tmp_path / "chromium-profile"
    profile.mkdir()
    proc = subprocess.Popen([exe, *FLAGS, f"--user-data-dir={profile}", "about:blank"], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        port_file = profile / "DevToolsActivePort"  # Chromium writes its port here once it listens
        end = time.monotonic() + 60.0
        while len(port_file.read_text().split()) < 2 if port_file.exists() else True:
            assert proc.poll() is None, f"chromium exited with {proc.returncode}"
            assert time.monotonic() < end, "chromium never opened its DevTools port"
            time.sleep(0.05)
        port = int(port_file.read_text().split()[0])
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10) as answer:
            pages = json.load(answer)
        page = next(p for p in pages if p["type"] == "page")
        with connect(page["webSocketDebuggerUrl"], max_size=None, open_timeout=30) as ws:
            yield Browser(ws)
    finally:
        with contextlib.suppress(Exception):
            stop_process_group(proc)
