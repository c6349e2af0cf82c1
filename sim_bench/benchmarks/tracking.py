"""Video tracking speed: decoding only versus decoding plus tracking, 1280x720 at 60 fps.

Renders a clip with the synthetic camera (noise, blur, flicker; capsule moving at
5 mm/s), writes it with each codec, then in the same run times OpenCV decoding alone
and ``tracking.track_video`` (decoding + markers + detection + tracking + kinematics)
on the same file. Prints frames per second (wall clock, best run), the tracking overhead over decoding
in CPU time (steadier on a shared machine) and wall time (goal < 25 %), and the speed
against real time (goal >= 5x).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from sim_bench.camera import CameraConfig, SyntheticCamera, Trajectory, write_video
from tracking import track_video


def _decode_only(path: Path) -> tuple[int, float, float]:
    wall, cpu = time.perf_counter(), time.process_time()
    cap = cv2.VideoCapture(str(path))
    n = 0
    while cap.read()[0]:
        n += 1
    cap.release()
    return n, time.perf_counter() - wall, time.process_time() - cpu


def _track(path: Path) -> tuple[int, float, float]:
    wall, cpu = time.perf_counter(), time.process_time()
    result = track_video(path)
    return result.frames, time.perf_counter() - wall, time.process_time() - cpu


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sim_bench.benchmarks tracking", description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=6.0, help="clip length [s] (default 6)")
    parser.add_argument("--repeats", type=int, default=3, help="timing repeats, best kept (default 3)")
    parser.add_argument("--codecs", default="MJPG,MP4V", help="comma-separated FourCCs (default MJPG,MP4V)")
    args = parser.parse_args(argv)
    cv2.setNumThreads(1)
    fps = 60.0
    config = CameraConfig(width=1280, height=720, fps=fps, noise_sigma=3.0, flicker_amplitude=0.05)
    camera = SyntheticCamera(config)
    t = np.linspace(0.0, args.seconds + 1.0, 2001)
    trajectory = Trajectory(t, np.where(t > 0.5, 5e-3 * (t - 0.5), 0.0), sync=t >= 0.5)
    print(f"1280x720 @ {fps:.0f} fps, {args.seconds:.1f} s clip, OpenCV {cv2.__version__}, 1 OpenCV thread, best of {args.repeats} interleaved runs")
    with tempfile.TemporaryDirectory() as tmp:
        for codec in args.codecs.split(","):
            path = Path(tmp) / f"clip_{codec}.avi"
            write_video(camera, trajectory, path, duration_s=args.seconds, codec=codec)
            runs = [(_decode_only(path), _track(path)) for _ in range(args.repeats)]
            n = runs[0][0][0]
            wall_decode, wall_track = (min(r[i][1] for r in runs) for i in (0, 1))
            cpu_decode, cpu_track = (min(r[i][2] for r in runs) for i in (0, 1))
            print(f"{codec:5s} decode only {n / wall_decode:7.1f} fps | decode+track {n / wall_track:7.1f} fps | "
                  f"tracking overhead {100 * (cpu_track / cpu_decode - 1):5.1f} % CPU, "
                  f"{100 * (wall_track / wall_decode - 1):5.1f} % wall (goal < 25 %) | "
                  f"{n / wall_track / fps:5.1f}x real time (goal >= 5x)")
    return 0
