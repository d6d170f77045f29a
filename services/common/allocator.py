"""The C allocator's thresholds for a process that handles large frames (one call at start).

A frame's large arrays (FPHT's phase stacks: 8 shifted copies of a band, 20 MB at 2 MP) are freed
and allocated again for the next band and frame. glibc returns such blocks to the kernel (mmap
above its threshold, heap trimming above another), and every page of the next frame's arrays
then faults in afresh: 2000-3000 faults and 7-9 ms of system time per 2 MP frame in FPHT.
Raising both thresholds keeps the freed pages in the process for the next frame, at the price of
up to TRIM_THRESHOLD_BYTES of free memory held per process.
"""

from __future__ import annotations

import ctypes
import ctypes.util

MMAP_THRESHOLD_BYTES = 64 << 20  # larger than any one array of a 2 MP frame
TRIM_THRESHOLD_BYTES = 128 << 20  # free memory a process keeps at the top of its heap
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3  # mallopt parameters (malloc.h)


def retain_freed_memory() -> bool:
    """Let glibc keep freed large blocks for reuse (thresholds above); False where the C library
    is not glibc (nothing changed)."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    return bool(mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES) and mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES))


__all__ = ["retain_freed_memory", "MMAP_THRESHOLD_BYTES", "TRIM_THRESHOLD_BYTES"]
