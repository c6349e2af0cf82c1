"""Video tracking speed: decoding only versus decoding plus tracking, 1280x720 at 60 fps.

Renders a clip with the synthetic camera (noise, blur, flicker; capsule moving at
5 mm/s; its rendering rate is printed too), writes it with each codec, then times
OpenCV decoding alone and ``tracking.track_video`` (decoding + markers + detection +
tracking + LED + kinematics) on the same file in the same run: one untimed warm-up
of each (file in the page cache, libraries loaded), then ``--repeats`` interleaved
runs. Prints the median and range of frames per second (wall clock), the tracking
overhead over decoding to BGR in CPU time (steadier on a shared machine) and wall
time (goal < 25 %), and the speed against real time (goal >= 5x) by wall clock and by
CPU time (on one free core; other load slows the wall clock, not the CPU time). The tracker
decodes to the luma plane, skipping the colour conversion, so its own cost is also
given against decoding to luma alone.

``--process`` times whole processes instead, as a user runs them: ``capsule-rig track``
(imports, decoding, tracking, the CSV) against a process that only imports OpenCV and
decodes the file to BGR, interleaved, and prints the ratio and the speed against real
time by wall clock (goals: within 25 % of decoding alone, >= 5x real time).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Callable

import cv2
import numpy as np

from sim_bench.camera import CameraConfig, SyntheticCamera, Trajectory, write_video
from tracking import track_video
from tracking.video import VideoFile


def _timed(count_frames: Callable[[], int]) -> tuple[int, float, float]:
    """Frames ``count_frames()`` handled, and the wall and CPU time [s] it took."""
    wall, cpu = time.perf_counter(), time.process_time()
    n = count_frames()
    return n, time.perf_counter() - wall, time.process_time() - cpu


def _read_all(cap: cv2.VideoCapture) -> int:
    n = 0
    while cap.read()[0]:
        n += 1
    cap.release()
    return n


def _decode_only(path: Path) -> tuple[int, float, float]:
    """Frames, wall and CPU time [s] of decoding to BGR, as ``cv2.VideoCapture.read`` gives it."""
    return _timed(lambda: _read_all(cv2.VideoCapture(str(path))))


def _decode_luma(path: Path) -> tuple[int, float, float]:
    """Frames, wall and CPU time [s] of decoding to the luma plane (no colour conversion)."""
    return _timed(lambda: sum(1 for _ in VideoFile(path, luma=True)))


def _track(path: Path) -> tuple[int, float, float]:
    """Frames, wall and CPU time [s] of the whole ``track_video`` call."""
    return _timed(lambda: track_video(path).frames)


_DECODE = "import sys, cv2\ncap = cv2.VideoCapture(sys.argv[1])\nwhile cap.read()[0]:\n    pass\n"


def _process(command: list[str]) -> tuple[float, float]:
    """Wall and CPU time [s] of running ``command`` to its end."""
    start = time.perf_counter()
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    _, status, usage = os.wait4(process.pid, 0)
    wall = time.perf_counter() - start
    process.returncode = os.waitstatus_to_exitcode(status)
    if process.returncode != 0:
        raise RuntimeError(f"{' '.join(command)} failed: {process.stderr.read()[-2000:]}")
    process.stderr.close()
    return wall, usage.ru_utime + usage.ru_stime


def _processes(path: Path, out: Path, repeats: int, seconds: float) -> None:
    """``capsule-rig track`` against decoding alone, as whole processes."""
    track = [sys.executable, "-m", "rig.cli", "track", str(path), "--out", str(out)]
    decode = [sys.executable, "-c", _DECODE, str(path)]
    _process(decode), _process(track)
    runs = np.array([(*_process(decode), *_process(track)) for _ in range(repeats)])
    print(f"      processes: decode only {_spread(runs[:, 0])} s wall, {np.median(runs[:, 1]):.1f} s CPU | "
          f"capsule-rig track {_spread(runs[:, 2])} s wall, {np.median(runs[:, 3]):.1f} s CPU")
    print(f"      capsule-rig track / decoding alone {_spread(100 * (runs[:, 2] / runs[:, 0] - 1))} % wall "
          f"(goal < 25 %) | {_spread(seconds / runs[:, 2])} x real time (goal >= 5x)")


def _spread(values) -> str:
    """Median and range of a few figures, e.g. ``12.3 (11.0..14.1)``."""
    v = np.asarray(values, dtype=np.float64)
    return f"{np.median(v):6.1f} ({v.min():.1f}..{v.max():.1f})"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sim_bench.benchmarks tracking", description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=6.0, help="clip length [s] (default 6)")
    parser.add_argument("--repeats", type=int, default=5, help="timed repeats after one warm-up, median kept (default 5)")
    parser.add_argument("--codecs", default="MJPG,MP4V", help="comma-separated FourCCs (default MJPG,MP4V)")
    parser.add_argument("--process", action="store_true",
                        help="time whole processes: capsule-rig track against decoding alone (imports included)")
    args = parser.parse_args(argv)
    cv2.setNumThreads(1)
    fps = 60.0
    config = CameraConfig(width=1280, height=720, fps=fps, noise_sigma=3.0, flicker_amplitude=0.05)
    camera = SyntheticCamera(config)
    t = np.linspace(0.0, args.seconds + 1.0, 2001)
    trajectory = Trajectory(t, np.where(t > 0.5, 5e-3 * (t - 0.5), 0.0), sync=t >= 0.5)
    print(f"1280x720 @ {fps:.0f} fps, {args.seconds:.1f} s clip, OpenCV {cv2.__version__}, 1 OpenCV thread, "
          f"warm-up + {args.repeats} interleaved runs, median (range)")
    start = time.perf_counter()
    rendered = sum(1 for _ in camera.frames(trajectory, duration_s=1.0))
    print(f"synthetic camera renders {rendered / (time.perf_counter() - start):.1f} frames/s (noise, blur, flicker)")
    with tempfile.TemporaryDirectory() as tmp:
        for codec in args.codecs.split(","):
            path = Path(tmp) / f"clip_{codec}.avi"
            write_video(camera, trajectory, path, duration_s=args.seconds, codec=codec)
            if args.process:
                print(f"{codec:5s}")
                _processes(path, Path(tmp) / "track.csv", args.repeats, args.seconds)
                continue
            _decode_only(path), _decode_luma(path), _track(path)
            runs = [(_decode_only(path), _decode_luma(path), _track(path)) for _ in range(args.repeats)]
            n = runs[0][0][0]
            decode, luma, track = (np.array([r[i][1:] for r in runs]) for i in (0, 1, 2))
            print(f"{codec:5s} decode only {_spread(n / decode[:, 0])} fps, {np.median(decode[:, 1]) * 1e3 / n:.2f} ms CPU/frame | "
                  f"decode+track {_spread(n / track[:, 0])} fps, {np.median(track[:, 1]) * 1e3 / n:.2f} ms CPU/frame")
            print(f"      tracking overhead {_spread(100 * (track[:, 1] / decode[:, 1] - 1))} % CPU, "
                  f"{_spread(100 * (track[:, 0] / decode[:, 0] - 1))} % wall (goal < 25 %) | "
                  f"{_spread(n / track[:, 0] / fps)} x real time (goal >= 5x; "
                  f"{_spread(n / track[:, 1] / fps)} x by CPU time, i.e. on one free core)")
            print(f"      decode to luma only {_spread(n / luma[:, 0])} fps, {np.median(luma[:, 1]) * 1e3 / n:.2f} ms CPU/frame | "
                  f"tracking on top of it {_spread(100 * (track[:, 1] / luma[:, 1] - 1))} % CPU, "
                  f"{_spread(100 * (track[:, 0] / luma[:, 0] - 1))} % wall")
    return 0
