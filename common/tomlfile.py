"""A TOML data file read into its schema: one clear error for a file that is not TOML, or not of that shape."""

import tomllib
from typing import TypeVar

import msgspec

T = TypeVar("T")


def parse_toml(text: str, kind: type[T], what: str) -> T:
    """``text`` as a ``kind``; a ValueError naming ``what`` (the file, as a person knows it) when it is malformed."""
    try:
        return msgspec.convert(tomllib.loads(text), kind)
    except (tomllib.TOMLDecodeError, msgspec.ValidationError) as exc:
        raise ValueError(f"{what} is malformed: {exc}") from None
