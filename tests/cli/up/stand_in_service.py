"""A stand-in service that really joins the bus: `python stand_in_service.py NAME [bus flags]`.

It opens a session with the flags `aura up` gives every service and holds its liveliness token until
SIGINT or SIGTERM, as a real service would.
"""

from typing import Annotated

import typer

from aura.common.bus import open_bus
from aura.common.cli import ConfigOption, ConnectOption, ListenOption, LogLevelOption, ZenohOption, bus_from_flags
from aura.common.logs import setup_logging
from aura.common.service import shutdown_on_signals


def main(
    name: Annotated[str, typer.Argument()],
    config: ConfigOption = None,
    zenoh: ZenohOption = None,
    connect: ConnectOption = None,
    listen: ListenOption = None,
    log_level: LogLevelOption = "INFO",
) -> None:
    setup_logging(log_level)
    bus_config = bus_from_flags(config, zenoh, connect, listen)
    with shutdown_on_signals() as stop, open_bus(bus_config, name.replace("-", "_")):
        stop.wait()


if __name__ == "__main__":
    typer.run(main)
