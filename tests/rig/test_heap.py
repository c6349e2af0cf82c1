"""Frames freed back to the operating system: glibc's mmap threshold fixed for a session."""

import platform
import subprocess
import sys

import pytest

PROBE = """
import sys, numpy as np
from rig.engine.heap import map_frames
def resident_kb():
    return next(int(line.split()[1]) for line in open("/proc/self/status") if line.startswith("VmRSS:"))
if sys.argv[1] == "mapped":
    assert map_frames()
large = np.ones(4_000_000, np.uint8)
del large                                  # glibc raises its mmap threshold past a frame's size
before, kept = resident_kb(), []
for _ in range(20):
    frame = np.ones((720, 1280, 3), np.uint8)
    kept.append(np.ones(64, np.uint8))     # small allocations in between, as in a pipeline
    del frame
print(resident_kb() - before)
"""


def _retained_kb(mode: str) -> int:
    done = subprocess.run([sys.executable, "-c", PROBE, mode], capture_output=True, text=True, check=True)
    return int(done.stdout)


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="glibc's mallopt")
def test_freed_frames_go_back_to_the_system_once_the_threshold_is_fixed():
    assert _retained_kb("plain") > 2000            # a 2.7 MB frame left in the heap
    assert _retained_kb("mapped") < 500
