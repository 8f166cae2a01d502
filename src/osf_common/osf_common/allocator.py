"""The C allocator told to keep memory it is handed back, so the next call does not fault it in.

Torch's CPU tensors come from malloc. A render or an MPPI replan makes and frees tens to hundreds
of MB of temporaries a call; by default glibc gives the top of its heap back to the kernel once
more than a (dynamic) threshold of it is free, and every call then page-faults the same memory
in again: measured on the 2-core machine, 8.7 thousand faults a 128x128 three-object render (about
a third of its 70 ms) and over 100 thousand an MPPI replan (1.2-1.3 s against 0.86 s kept). Kept,
a process stays at its peak (a few hundred MB for the estimator and the planner) and stops
faulting. Blocks over 32 MB are still mapped for each use, as glibc allows no higher threshold.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools

M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3     # glibc's mallopt parameters
KEEP_FREE_BYTES = 2 ** 31 - 1                    # the most mallopt takes (an int)
MMAP_THRESHOLD_BYTES = 32 * 1024 * 1024          # glibc's ceiling for it on 64-bit


@functools.cache
def keep_freed_memory() -> bool:
    """Once per process: keep freed memory for reuse. False where the C library is not glibc's
    (nothing is changed there)."""
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name)
        mallopt = libc.mallopt
    except (OSError, AttributeError, TypeError):
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    return bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES)) and bool(
        mallopt(M_TRIM_THRESHOLD, KEEP_FREE_BYTES))
