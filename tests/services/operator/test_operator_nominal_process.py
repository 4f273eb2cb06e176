"""The operator's nominal mark travels like every other event: a detector that starts after the mark was sent,
while the client still runs, gets it from the client's cache."""

from typing import Any

import pytest
from rich.console import Console

from aura.common.bus import Inbox, open_bus
from aura.common.schemas import Control, decode
from aura.common.taxonomy import load_taxonomy
from aura.services.operator.client import OperatorClient

pytestmark = pytest.mark.integration


@pytest.mark.parametrize("wait", [0.0, 0.3])  # the interactive client's mark, and `aura operator nominal`'s
def test_a_nominal_mark_reaches_a_detector_that_starts_after_it(free_port: Any, bus_root: str, peer: Any,
                                                                zenoh_session: Any, wait: float) -> None:
    port = free_port()
    with zenoh_session(listen=[f"tcp/127.0.0.1:{port}"]), open_bus(peer(bus_root, port), "operator") as bus:
        client = OperatorClient(bus, load_taxonomy(), Console(quiet=True))
        heard = client.nominal(True, wait=wait)
        assert not (wait and heard)  # no detector listened when it was sent
        with open_bus(peer(bus_root, port), "detector") as detector:
            inbox = Inbox()
            detector.subscribe(detector.keys.detector_control, inbox, tag="control")
            message = inbox.get(timeout=10.0)
    assert message is not None, "the mark was lost: it went out on a publisher without a cache"
    control = decode(message.payload, Control)
    assert control.command == "nominal" and control.nominal is True and control.by == "operator"
