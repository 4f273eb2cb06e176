"""The console's settings: the `[console]` section of AURA's configuration file."""

from typing import Annotated

import msgspec

Positive = Annotated[float, msgspec.Meta(gt=0.0)]


class ConsoleSettings(msgspec.Struct, kw_only=True, forbid_unknown_fields=True):
    host: str = "127.0.0.1"  # the page is for this machine; 0.0.0.0 shows it to the network, unauthenticated
    port: Annotated[int, msgspec.Meta(ge=0, le=65535)] = 8470  # 0: any free port (the URL is logged)
    history_timeout: Positive = 2.0  # seconds to wait for agent_b's history of the sessions opened before us
    resend_every: Positive = 2.0  # a reply the agent has not answered is sent again this often (s)
    slow_after: Positive = 60.0  # ... until answered; past this long the page says so, once
    anomalies: Annotated[int, msgspec.Meta(ge=1)] = 200  # anomalies (with their windows) kept for the page
