"""The operator's grammar lives in :mod:`aura.common.commands`, shared with `aura console`; imported here too."""

from aura.common.commands import (
    Command,
    Local,
    Nominal,
    Problem,
    Say,
    parse,
    parse_command,
    to_control,
    to_turn,
)

__all__ = ["Command", "Local", "Nominal", "Problem", "Say", "parse", "parse_command", "to_control", "to_turn"]
