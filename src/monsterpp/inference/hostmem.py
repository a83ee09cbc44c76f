"""Host (CPU) memory: keep the process's resident size close to what its live tensors need.

PyTorch's CPU tensors come from the C allocator. glibc serves requests below its mmap threshold from
heap arenas and, by default, raises that threshold up to 32 MiB as large blocks are freed, so after the
first few forward passes most intermediate maps (a 1/4-resolution feature map of a 384x1248 pair is
10-20 MiB) live in arenas. Freed arena memory is reused but rarely returned, and the full-resolution
maps of the refinement (over 32 MiB, always mmapped) cannot reuse it.

:func:`limit_heap_retention` fixes the threshold at 1 MiB, so that large tensors are mmapped and go back
to the OS when freed. Measured with ``benchmarks/bench_memory.py`` (MonSter++ ViT-S, 384x1248, 2
threads): peak RSS 1633 -> 1232 MiB (x0.75), but about 35 % more CPU time, for the page faults of every
fresh mapping (thresholds of 4 / 8 / 12 / 16 MiB: peak 1292 / 1360 / 1323 / 1454 MiB, CPU time
+33 / +23 / +17 / +3 %). It is a process-wide trade of speed for memory, so the library applies it only
where a memory budget is asked for: ``predict(..., max_memory=...)`` and ``--max-memory``.
Other platforms and C libraries: a no-op.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys

__all__ = ["limit_heap_retention", "physical_memory", "DEFAULT_MMAP_THRESHOLD"]

#: Allocations of at least this many bytes are served by mmap (and unmapped when freed).
DEFAULT_MMAP_THRESHOLD = 1 << 20
_M_MMAP_THRESHOLD = -3  # glibc's mallopt parameter number
_applied = None


def limit_heap_retention(threshold: int = DEFAULT_MMAP_THRESHOLD) -> bool:
    """Serve host allocations of ``threshold`` bytes or more with mmap (glibc ``mallopt``), once per
    process. Returns whether the setting is in effect (False on non-glibc systems)."""
    global _applied
    if _applied is not None:
        return _applied
    _applied = False
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    _applied = mallopt(_M_MMAP_THRESHOLD, int(threshold)) == 1
    return _applied


def physical_memory() -> int:
    """This machine's physical memory in bytes (``max_memory="auto"``); 16 GiB where the system cannot tell."""
    try:
        return int(os.sysconf("SC_PAGE_SIZE")) * int(os.sysconf("SC_PHYS_PAGES"))
    except (AttributeError, ValueError, OSError):
        return 16 << 30
