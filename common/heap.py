"""Freed heap memory handed back to the system (glibc's malloc_trim), where the allocator would keep it.

glibc keeps what a process freed in its heaps and arenas (one per thread that allocated: Zenoh's callback threads
make the payloads a service's loop later frees), so resident memory stays at the high-water mark of every arena:
it rises by steps over a long run and reads as growth though nothing is held. A picture freed 10-22 MB of figure
buffers that glibc kept until trimmed (measured in-process).
"""

import ctypes
import ctypes.util
import functools
from collections.abc import Callable


@functools.cache
def _malloc_trim() -> Callable[[int], int] | None:
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name)
        trim: Callable[[int], int] = libc.malloc_trim
    except (OSError, AttributeError):  # not glibc (musl, macOS): its allocator is left as it is
        return None
    return trim


def available() -> bool:
    return _malloc_trim() is not None


def give_back() -> None:
    """Return the free memory of every arena to the system; nothing where the C library has no malloc_trim."""
    if (trim := _malloc_trim()) is not None:
        trim(0)
