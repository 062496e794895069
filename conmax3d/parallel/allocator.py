"""Keep freed memory in the process: fewer page faults in the per-frame loop (glibc).

Each frame allocates and frees arrays of a few megabytes (the image, its masks, the
network's activations). With glibc's defaults those are mapped fresh for each frame and
their pages faulted in again (``mmap`` above a threshold that starts at 128 KiB, and heap
tops over 128 KiB returned to the system). Raising both thresholds lets the allocator reuse
the pages (measurements: docs/design.md, "Speed without changing the picks").
:func:`keep_freed_memory` is called by the CLI, once per process; forked workers inherit it.
A library caller may call it too. Elsewhere than glibc it does nothing.
"""

from __future__ import annotations

import ctypes
import functools
import logging

log = logging.getLogger(__name__)

#: ``mallopt`` parameters (glibc's malloc.h).
M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3

#: Allocations above this are mapped, not taken from the heap (glibc's 64-bit maximum).
MMAP_THRESHOLD = 32 * 1024 * 1024
#: Free memory at the heap's top above this is returned to the system.
TRIM_THRESHOLD = 64 * 1024 * 1024


@functools.cache
def keep_freed_memory() -> bool:
    """Raise glibc's mmap and trim thresholds for this process; whether it took effect."""
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):  # not glibc (macOS, Windows, musl without it)
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    ok = mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD) == 1
    ok = mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD) == 1 and ok
    log.debug("allocator thresholds %s", "raised" if ok else "not raised")
    return ok
