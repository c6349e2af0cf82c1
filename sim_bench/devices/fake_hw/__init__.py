"""Fake RP2040 hardware modules (``machine``, ``rp2``, ``micropython``) for running the
firmware under CPython, on a simulated ``Chip`` whose pin history is recorded.

``install()`` puts the fakes into ``sys.modules`` under their MicroPython names; the
firmware then imports them as on the board. Each thread that runs firmware must make
its chip current with ``with chip.activated(): ...``.
"""

from __future__ import annotations

import sys

from sim_bench.devices.fake_hw import machine, micropython, rp2
from sim_bench.devices.fake_hw.chip import SYSTEM_CLOCK_HZ, Chip, ChipClock, current_chip

__all__ = ["Chip", "ChipClock", "SYSTEM_CLOCK_HZ", "current_chip", "install"]

FAKES = {"machine": machine, "rp2": rp2, "micropython": micropython}


def install() -> None:
    """Make ``import machine``, ``import rp2`` and ``import micropython`` load the fakes.

    Refuses to shadow a different module already imported under one of those names.
    """
    for name, module in FAKES.items():
        present = sys.modules.get(name)
        if present is not None and present is not module:
            raise RuntimeError(f"a module named {name!r} is already imported: {present!r}")
        sys.modules[name] = module
