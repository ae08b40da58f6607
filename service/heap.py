"""Return freed heap memory to the operating system (glibc ``malloc_trim``).

A long-running service that builds and drops many small GTSAM objects per frame (factor
graphs, Bayes-tree cliques) leaves freed memory inside glibc's arenas: resident memory
then creeps up although nothing is leaked. Measured here with the factor graph's
fixed-lag smoother over a 1-hour flight: RSS 210 -> 220 MiB without trimming, flat at
213-215 MiB with ``malloc_trim(0)`` every 600 frames (``docs/service.md``, "Memory").
"""

from __future__ import annotations

import ctypes
import ctypes.util
from collections.abc import Callable

__all__ = ["heap_trimmer"]


def heap_trimmer() -> Callable[[], bool] | None:
    """A function that trims the C heap (True if memory was returned), or None off glibc."""
    name = ctypes.util.find_library("c")
    if name is None:
        return None
    try:
        libc = ctypes.CDLL(name)
        trim = libc.malloc_trim
    except (OSError, AttributeError):  # musl, macOS: no malloc_trim
        return None
    trim.argtypes = [ctypes.c_size_t]
    trim.restype = ctypes.c_int

    def run() -> bool:
        return bool(trim(0))

    return run
