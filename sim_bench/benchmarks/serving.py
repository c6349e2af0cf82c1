"""Reply times of the twin's simulated supply while the world integrates, against a GIL-holding integrator.

A host asks the simulated KA3005P for its output voltage (``VOUT1?``) every 50 ms while another thread of the same process integrates the twin's world in
long stretches, as ``World.reset`` does after a trial's analysis: once with the world's
compiled integrator, which releases the GIL, and once, as the baseline measured in the
same run, with the same kernel compiled to hold it. Prints the median and worst reply
time and the replies missed (none within 0.5 s, the driver's timeout) of each, and the
ratio of the worst reply times.
"""

from __future__ import annotations

import argparse
import threading
import time
from contextlib import contextmanager

import numba
import numpy as np
import serial

from sim_bench import world as world_module
from sim_bench.coil import CoilDrive
from sim_bench.devices.ka3005p import SimulatedKa3005p
from sim_bench.world import World, WorldConfig

QUERY_GAP_S = 0.05
TIMEOUT_S = 0.5


class _SteadyDrive:
    """3 V on the coil throughout: each stretch is one call of the integrator."""

    def segments(self, t0: float, t1: float) -> list[tuple[float, float]]:
        return [(t0, 3.0)]


@contextmanager
def _integrator(kernel):
    """The world integrates with ``kernel`` inside the block."""
    original = world_module._integrate
    world_module._integrate = kernel
    try:
        yield
    finally:
        world_module._integrate = original


def _reply_times(seconds: float, stretch_s: float) -> tuple[np.ndarray, int]:
    """Reply times [s] of the queries answered, and the number missed, over ``seconds`` [s]
    of integrating the world ``stretch_s`` [s] at a time."""
    world = World(WorldConfig(), CoilDrive(), _SteadyDrive(), 0.0)
    world.warm_up()
    done = threading.Event()

    def integrate() -> None:
        while not done.is_set():
            world.advance_to(world.time + stretch_s)

    times, missed = [], 0
    with SimulatedKa3005p() as device, serial.serial_for_url(device.path, 9600, timeout=TIMEOUT_S) as port:
        worker = threading.Thread(target=integrate, daemon=True)
        worker.start()
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            port.reset_input_buffer()
            start = time.monotonic()
            port.write(b"VOUT1?")
            if len(port.read(5)) == 5:
                times.append(time.monotonic() - start)
            else:
                missed += 1
                time.sleep(TIMEOUT_S)
            time.sleep(QUERY_GAP_S)
        done.set()
        worker.join()
    return np.array(times), missed


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sim_bench.benchmarks serving", description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=5.0, help="querying time per integrator [s] (default 5)")
    parser.add_argument("--stretch", type=float, default=4.0, help="world time integrated per call [s] (default 4)")
    args = parser.parse_args(argv)
    holding = numba.njit(nogil=False)(world_module._integrate.py_func)
    with _integrator(holding):
        held, held_missed = _reply_times(args.seconds, args.stretch)
    released, released_missed = _reply_times(args.seconds, args.stretch)

    def row(name: str, times: np.ndarray, missed: int) -> str:
        median = np.median(times) * 1e3 if times.size else float("nan")
        worst = times.max() * 1e3 if times.size else float("nan")
        return f"{name:<24} {times.size:>7} {median:>10.1f} {worst:>10.1f} {missed:>7}"

    print(f"VOUT1? queries while the world integrates {args.stretch:g} s stretches in another thread, {args.seconds:g} s each")
    print(f"{'integrator':<24} {'replies':>7} {'median ms':>10} {'worst ms':>10} {'missed':>7}")
    print(row("holds the GIL (baseline)", held, held_missed))
    print(row("releases the GIL", released, released_missed))
    if held.size and released.size:
        print(f"baseline / released: median {np.median(held) / np.median(released):.1f}, worst {held.max() / released.max():.1f}")
    return 0
