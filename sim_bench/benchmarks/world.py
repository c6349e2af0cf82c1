"""Twin world speed: seconds of capsule motion integrated per wall second, against the model's closed form.

Integrates the world (velocity-dependent friction, force falloff, RL coil current,
5 µs steps) over a 10 s drive at T = 30 ms, D = 0.8, P_d = 6.8 mN, and in the same run
the exact closed-form model (``sim_bench.model.simulate``) over the same span, then the
world together with the twin camera's rendering at 640 x 360, 30 fps. Prints each as a
multiple of real time (the twin needs >= 1x) and the world's cost against the model's.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from sim_bench.camera import CameraConfig, SyntheticCamera, Trajectory
from sim_bench.coil import CoilDrive
from sim_bench.model.simulate import simulate
from sim_bench.params import Excitation, ModelParams
from sim_bench.world import SquareWaveDrive, World, WorldConfig


def _world(seconds: float, drive: SquareWaveDrive, coil: CoilDrive) -> float:
    world = World(WorldConfig(), coil, drive, 0.0)
    start = time.perf_counter()
    world.advance_to(seconds)
    return time.perf_counter() - start


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sim_bench.benchmarks world", description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="simulated span [s] (default 10)")
    parser.add_argument("--repeats", type=int, default=3, help="timing repeats, best kept (default 3)")
    args = parser.parse_args(argv)
    coil = CoilDrive()
    period, duty = 30e-3, 0.8
    volts = coil.voltage_for_force(6.8e-3, 0.04, on_time_s=duty * period, period_s=period)
    drive = SquareWaveDrive(period, duty, volts)
    _world(0.1, drive, coil)
    simulate(ModelParams(), Excitation(period=period, duty=duty, force=6.8e-3), 0.1)
    world_s = min(_world(args.seconds, drive, coil) for _ in range(args.repeats))
    model_s = []
    for _ in range(args.repeats):
        start = time.perf_counter()
        simulate(ModelParams(), Excitation(period=period, duty=duty, force=6.8e-3), args.seconds)
        model_s.append(time.perf_counter() - start)
    model_s = min(model_s)

    world = World(WorldConfig(), coil, drive, 0.0)
    camera = SyntheticCamera(CameraConfig(width=640, height=360, fps=30.0, px_per_mm=5.0, noise_sigma=2.0,
                                          jpeg_quality=90, exposure_s=0.004))
    trajectory = Trajectory.from_functions(world.capsule_position, lambda t: np.ones(np.shape(t), bool))
    frames = int(args.seconds * 30)
    start = time.perf_counter()
    for k in range(frames):
        camera.render(k / 30.0, trajectory, index=k)
    filmed_s = time.perf_counter() - start

    print(f"{args.seconds:.0f} s of motion at T = 30 ms, D = 0.8, P_d = 6.8 mN, best of {args.repeats}")
    print(f"world (5 us steps)         {world_s * 1e3:8.1f} ms  {args.seconds / world_s:8.1f}x real time")
    print(f"model closed form          {model_s * 1e3:8.1f} ms  {args.seconds / model_s:8.1f}x real time")
    print(f"world / model cost         {world_s / model_s:8.2f}")
    print(f"world + camera 640x360@30  {filmed_s * 1e3:8.1f} ms  {args.seconds / filmed_s:8.1f}x real time (goal >= 1x)")
    return 0
