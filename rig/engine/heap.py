"""Camera frames handed back to the operating system when freed.

A live film allocates and frees a frame-sized buffer many times a second (the camera's
image, its JPEG, the tracker's crops). glibc serves allocations above its mmap threshold
with their own mapping, released on free, but after the first such free it raises the
threshold to that size, and from then on frames come from the heap, whose arenas
fragment under several threads: a controlled run's resident memory grew by about 6 MB a
minute that way, with nothing held in Python. Fixing the threshold keeps frames mapped.
"""

from __future__ import annotations

import ctypes
import ctypes.util

M_MMAP_THRESHOLD = -3
"""glibc's ``mallopt`` parameter number for the mmap threshold."""
FRAME_THRESHOLD_BYTES = 256 * 1024
"""Allocations from this size on get a mapping of their own (a 640 x 360 grey frame is 230 kB)."""


def map_frames() -> bool:
    """Fix glibc's mmap threshold at :data:`FRAME_THRESHOLD_BYTES` for this process; False
    where the C library is not glibc (nothing changes there)."""
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name)
        mallopt = libc.mallopt
    except (OSError, AttributeError, TypeError):
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    return mallopt(M_MMAP_THRESHOLD, FRAME_THRESHOLD_BYTES) == 1
