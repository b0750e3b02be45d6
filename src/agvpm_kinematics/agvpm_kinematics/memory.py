"""Process-wide allocator setting for repeated large batches (opt-in).

A batch call on 100,000 samples returns about 70 MB of fresh arrays (one block, see
:func:`agvpm_kinematics.platform_ik`). glibc serves blocks above its mmap threshold (at most
32 MiB) with fresh pages from the kernel, which zeroes them on first touch, and gives freed
ones back: every call of a loop over batches pays ~20-30 ms of page faults per 70 MB on this
machine, a quarter to a third of the call. :func:`keep_freed_memory` raises the mmap and
trim thresholds with ``mallopt`` so that freed blocks stay in the heap and the next call
reuses them (warm pages, no faults). The price: the process keeps its high-water mark of
heap memory instead of returning it to the system.

It changes the whole process, so the library never calls it itself; the offline analysis
tool and the benchmarks do (the benchmarks print both figures). Not glibc (musl, macOS):
a no-op that returns False.
"""

from __future__ import annotations

import ctypes
import ctypes.util

__all__ = ['keep_freed_memory']

_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3


def keep_freed_memory(mmap_threshold: int = 1 << 30,
                      trim_threshold: int = (1 << 31) - 1) -> bool:
    """Keep freed large blocks in this process's heap for reuse (glibc ``mallopt``).

    Parameters
    ----------
    mmap_threshold : int
        Blocks up to this size [bytes] come from the heap instead of their own mapping
        (glibc's own threshold adapts up to 32 MiB only; 1 GiB by default here).
    trim_threshold : int
        Free heap memory at the top kept instead of being returned to the system [bytes]
        (a C int: at most 2 GiB - 1).

    Returns
    -------
    bool
        True if both settings were applied (glibc), False otherwise.
    """
    name = ctypes.util.find_library('c')
    if name is None:
        return False
    try:
        libc = ctypes.CDLL(name)
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    mallopt.restype = ctypes.c_int
    return bool(mallopt(_M_MMAP_THRESHOLD, int(mmap_threshold))
                and mallopt(_M_TRIM_THRESHOLD, int(trim_threshold)))
