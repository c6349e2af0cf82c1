"""Reading a campaign recording as the report and identification do, against decoding every message of it.

Writes a demo-sized campaign file with the recorder the engine uses (``--trials`` trials of
``--frames`` 640x360 JPEG frames from the synthetic camera, with the supply readbacks
between them, then each trial's tracked frames, image annotations and ten twin-truth samples
per frame), or takes ``--mcap FILE``, and reads it three ways in the same run: every topic
decoded (the baseline: what the report did before it read by topic), the report's history
figure (``/tracking/capsule`` and ``/twin/truth`` of three trials) and identification
(``/tracking/capsule`` and ``/trial/spec`` of every trial). Prints the median wall and CPU
time of ``--repeats`` reads and the peak of Python allocations (tracemalloc, a separate
read) of each, and the baseline's multiple of each (goal: at least 4 in time and memory).
"""

from __future__ import annotations

import argparse
import tempfile
import time
import tracemalloc
from pathlib import Path
from typing import Callable

import cv2
import numpy as np

from rig.data.recording import CampaignRecorder, read_recording
from sim_bench.camera import CameraConfig, SyntheticCamera, Trajectory

FPS = 30.0
DISTINCT_FRAMES = 24
"""Frames rendered, then cycled: more than a chunk holds, so no chunk compresses a frame against its repeat"""
TRUTH_PER_FRAME = 10


def _frames(count: int) -> list[bytes]:
    """``count`` distinct JPEG frames of the capsule moving, as the twin camera films it."""
    camera = SyntheticCamera(CameraConfig(width=640, height=360, fps=FPS, noise_sigma=2.0))
    t = np.linspace(0.0, count / FPS + 1.0, 400)
    images = camera.frames(Trajectory(t, 5e-3 * t, sync=t >= 0.1), duration_s=count / FPS)
    return [cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 85])[1].tobytes() for image, _ in images][:count]


def _spec(trial: int) -> dict:
    return {"trial": trial, "setting": trial, "repeat": 0, "period_ms": 30.0, "duty": 0.8, "force_mN": 6.8, "cycles": 80,
            "duration_s": 2.4, "settle_s": 0.5, "rest_s": 0.1, "label": "", "voltage_V": 3.0, "current_limit_A": 1.0,
            "heat_J": 0.5}


def write_campaign(path: Path, trials: int, frames: int) -> None:
    """A campaign file shaped as the engine records one (topics, order, trial boundaries)."""
    jpegs = _frames(DISTINCT_FRAMES)
    recorder = CampaignRecorder(path)
    t_ns = time.time_ns()
    for trial in range(trials):
        recorder.write("/trial/spec", _spec(trial), t_ns)
        start = t_ns + 50_000_000
        times = start + (np.arange(frames) * 1e9 / FPS).astype(np.int64)
        for k, t in enumerate(times):
            recorder.write_image(jpegs[(trial * frames + k) % DISTINCT_FRAMES], int(t))
            if k % 10 == 0:
                recorder.write("/supply/readback", {"trial": trial, "t_s": k / FPS, "voltage_V": 3.0, "current_A": 0.7,
                                                    "output_on": True, "set_voltage_V": 3.0}, int(t))
        for k, t in enumerate(times):
            recorder.write("/tracking/capsule", {"trial": trial, "t_s": k / FPS, "x_mm": 0.15 * k, "y_mm": 0.0,
                                                 "confidence": 0.9, "uncertainty_mm": 0.01, "lost": False}, int(t))
            recorder.write("/camera/annotations", {"circles": [], "points": [], "texts": []}, int(t))
        for j in range(frames * TRUTH_PER_FRAME):
            t_s = j / (FPS * TRUTH_PER_FRAME)
            recorder.write("/twin/truth", {"trial": trial, "t_s": t_s, "x_mm": 5.0 * t_s, "xr_mm": 0.1, "force_mN": 6.8},
                           start + int(t_s * 1e9))
        recorder.flush()
        t_ns = int(times[-1]) + 500_000_000
    recorder.close()


def _measured(read: Callable[[], object], repeats: int) -> tuple[float, float, float, int]:
    """Median wall and CPU time [s] of ``repeats`` reads, the peak of Python allocations [B] of
    one more, and the messages a read gives."""
    walls, cpus = [], []
    for _ in range(repeats):
        wall, cpu = time.perf_counter(), time.process_time()
        messages = len(read().messages)
        walls.append(time.perf_counter() - wall)
        cpus.append(time.process_time() - cpu)
    tracemalloc.start()
    read()
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return float(np.median(walls)), float(np.median(cpus)), peak, messages


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sim_bench.benchmarks report", description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=44, help="trials of the written campaign (default 44, the demo's)")
    parser.add_argument("--frames", type=int, default=80, help="camera frames per trial (default 80)")
    parser.add_argument("--mcap", help="read this campaign file instead of writing one")
    parser.add_argument("--repeats", type=int, default=3, help="timed reads of each kind, median kept (default 3)")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(args.mcap) if args.mcap else Path(tmp) / "campaign.mcap"
        if not args.mcap:
            write_campaign(path, args.trials, args.frames)
        specs = [m.data["trial"] for m in read_recording(path, ["/trial/spec"]).messages]
        picks = sorted({specs[0], specs[len(specs) // 2], specs[-1]}) if specs else []
        reads = {
            "every topic (baseline)": lambda: read_recording(path),
            f"report: history of trials {', '.join(map(str, picks))}":
                lambda: read_recording(path, ("/tracking/capsule", "/twin/truth"), trials=picks),
            "identification: tracks and specs": lambda: read_recording(path, ("/tracking/capsule", "/trial/spec")),
        }
        print(f"{path.name}: {path.stat().st_size / 1e6:.0f} MB, {len(specs)} trials; median of {args.repeats} reads")
        print(f"{'read':<40} {'messages':>8} {'wall s':>8} {'CPU s':>8} {'peak MB':>8} {'x time':>7} {'x memory':>8}")
        baseline = None
        for name, read in reads.items():
            wall, cpu, peak, messages = _measured(read, args.repeats)
            baseline = baseline or (cpu, peak)
            print(f"{name:<40} {messages:>8} {wall:>8.2f} {cpu:>8.2f} {peak / 1e6:>8.1f} {baseline[0] / cpu:>7.1f} "
                  f"{baseline[1] / peak:>8.1f}")
    return 0
