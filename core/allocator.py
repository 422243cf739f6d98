"""Keep freed numpy buffers in the process instead of returning them to the OS.

The pipeline creates many short-lived arrays of 0.1-10 MB. With glibc's defaults each of
them is a fresh mmap whose pages fault in one by one on first touch, and freed heap memory
is trimmed back to the OS right away; on a 1,000 x 30 x 4 metric evaluation that
page-faulting is about a quarter of the run time. Raising the mmap and trim thresholds lets
malloc reuse the same memory from one array to the next. The price is that the process
keeps its high-water mark of memory (tens of MB here).

This changes a process-wide setting, so the library never does it on import: the
`occluscope` command calls `tune()` at start, and a planner embedding the core may call it
too.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys

_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
_MMAP_MAX = 32 * 1024 * 1024  # glibc's largest accepted mmap threshold on 64-bit
_TRIM = 1024 * 1024 * 1024

_done: bool | None = None


def tune() -> bool:
    """Apply the thresholds once; True if the C library accepted them (glibc on Linux),
    False elsewhere (nothing changes)."""
    global _done
    if _done is not None:
        return _done
    _done = False
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    mallopt.restype = ctypes.c_int
    _done = bool(mallopt(_M_MMAP_THRESHOLD, _MMAP_MAX)) and bool(mallopt(_M_TRIM_THRESHOLD, _TRIM))
    return _done
