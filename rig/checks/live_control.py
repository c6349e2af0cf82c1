"""Closed-loop control on the full twin rig: board firmware on its pty, the supply, the
twin camera filmed and tracked live; the twin's truth judges.

    python -m rig.checks.live_control [--fps 60] [--width 640 --height 360] [--memory-minutes 10 [--memory-only]]

Prints, for a velocity hold of 2.5 mm/s over 8 s through a +15 % friction step at 4 s:
each 1 s mean of the twin's true speed from 2 s on; the latency of each retune from the
frame's timestamp and from the frame reaching the rig (p50, p99, against one drive
period); the frames the twin camera dropped. For a move of 8 mm: where the capsule came
to rest. For a capsule occluded from 2.5 s: how long after the first hidden frame the
board reported its output stopped, and the supply off. With ``--memory-minutes``, the
process's resident memory over a hold of 0.05 mm/s that long (the capsule stays in view),
sampled every second (the twin's limits on one trial's length and heat raised to allow it).
"""

from __future__ import annotations

import argparse
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from rig.campaign import open_session
from rig.config import RigConfig
from rig.data.recording import read_recording
from rig.engine.plan import parse_plan

BOX = {"period_ms": 35.0, "force_mN": 6.8, "actuate": "duty", "duty": [0.3, 0.9]}
CONTROL_TOPICS = ["/control/state", "/control/command", "/control/stop", "/twin/truth", "/pwm/event", "/rig/power"]


def resident_mb() -> float:
    """This process's resident memory [MB] (Linux ``/proc/self/status``)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def run(data: Path, camera: dict, control: dict, world: dict | None = None, occlusions=(), sample_memory: bool = False,
        limits: dict | None = None):
    """One controlled run on the twin rig (``limits``: fields of the rig's safety limits);
    (status, recording, frames dropped, memory samples [MB])."""
    config = RigConfig.model_validate({"twin": {"camera": camera, "world": world or {}, "occlusions_s": list(occlusions)},
                                       "limits": limits or {}})
    plan = parse_plan({"name": "live-control", "control": {**BOX, **control}})
    memory: list[float] = []
    done = threading.Event()

    def sample() -> None:
        while not done.wait(1.0):
            memory.append(resident_mb())

    with open_session("sim", config, data) as session:
        sampler = threading.Thread(target=sample, daemon=True)
        if sample_memory:
            sampler.start()
        try:
            status = session.engine.run(plan)
        finally:
            done.set()
        dropped = getattr(session.rig.camera, "dropped", 0)
    return status, read_recording(status.mcap_path, topics=CONTROL_TOPICS), dropped, memory


def hold_growth(memory: list[float], hold_s: float, settle_s: float = 60.0) -> str:
    """How resident memory [MB], sampled every second from the run's start, grew while the
    hold itself ran: a straight line fitted from ``settle_s`` (the rig prepared, the
    trial under way) to ``hold_s`` (before the final analysis, whose peak is transient)."""
    during = np.asarray(memory[int(settle_s):int(hold_s)], dtype=np.float64)
    if during.size < 10:
        return "memory during the hold: too short a hold to fit"
    slope_per_s = np.polyfit(np.arange(during.size, dtype=np.float64), during, 1)[0]
    return (f"memory during the hold ({settle_s:.0f}-{hold_s:.0f} s): {during[0]:.0f} MB to {during[-1]:.0f} MB, "
            f"fitted growth {60.0 * slope_per_s:.2f} MB/min")


def truth(recording) -> tuple[np.ndarray, np.ndarray]:
    """The twin's true capsule displacement [mm] against time since the first pulse [s]."""
    rows = recording.on("/twin/truth")
    return np.array([m["t_s"] for m in rows]), np.array([m["x_mm"] for m in rows])


def second_means(recording, start_s: float, end_s: float) -> list[float]:
    """The twin's true mean speed [mm/s] over each whole second from ``start_s`` to ``end_s``."""
    t, x = truth(recording)
    return [float(np.interp(s + 1, t, x) - np.interp(s, t, x)) for s in np.arange(start_s, end_s - 1 + 1e-9, 1.0)]


def latencies(recording) -> tuple[np.ndarray, np.ndarray]:
    """Each retune's latency [ms] from the frame's timestamp and from its arrival at the rig."""
    commands = recording.on("/control/command")
    frame = np.array([c["latency_ms"] for c in commands])
    rig = np.array([c["rig_latency_ms"] for c in commands if c["rig_latency_ms"] is not None])
    return frame, rig


def stop_latency(recording) -> float:
    """From the first frame without the capsule to the board's report of its output stopped [s]."""
    (stop,) = recording.on("/control/stop")
    lost = [s["t_s"] for s in recording.on("/control/state") if s["position_mm"] is None]
    return float(stop["drive_stopped_t_s"] - lost[0])


def scenarios(data: Path, camera: dict, period_ms: float) -> None:
    """The hold through a friction step, the move, and the occlusion, printed."""
    status, recording, dropped, _ = run(data, camera, {"mode": "velocity", "target_mm_s": 2.5, "duration_s": 8.0},
                                        world={"friction_step_time_s": 4.0, "friction_step_factor": 1.15})
    means = second_means(recording, 2.0, 8.0)
    worst = max(abs(m / 2.5 - 1) for m in means)
    frame, rig = latencies(recording)
    print(f"velocity hold 2.5 mm/s, +15 % friction at 4 s ({status.state}): 1 s means from 2 s "
          f"{', '.join(f'{m:.3f}' for m in means)} mm/s; worst {100 * worst:.1f} % off "
          f"({'within' if worst <= 0.10 else 'OUTSIDE'} ±10 %)")
    print(f"  retune latency from the frame's timestamp: p50 {np.percentile(frame, 50):.1f} ms, "
          f"p99 {np.percentile(frame, 99):.1f} ms; from the frame reaching the rig: p50 {np.percentile(rig, 50):.1f} ms, "
          f"p99 {np.percentile(rig, 99):.1f} ms; one drive period {period_ms:.0f} ms; {len(frame)} retunes, "
          f"{dropped} frames dropped by the twin camera")
    status, recording, _, _ = run(data, camera, {"mode": "position", "target_mm": 8.0, "timeout_s": 12.0})
    t, x = truth(recording)
    print(f"move 8 mm ({status.state}): rests at {x[-1] - x[0]:.3f} mm by the twin's truth "
          f"(error {x[-1] - x[0] - 8.0:+.3f} mm)")
    status, recording, _, _ = run(data, camera, {"mode": "velocity", "target_mm_s": 2.5, "duration_s": 8.0},
                                  occlusions=[(2.5, 8.0)])
    power = [p for p in recording.on("/rig/power") if "controlled run stopped" in p["reason"]]
    print(f"occluded from 2.5 s ({status.state}): PWM reported stopped {1e3 * stop_latency(recording):.0f} ms after "
          f"the first hidden frame; supply off: {bool(power and power[0]['supply_output_off'])}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m rig.checks.live_control", description=__doc__.splitlines()[0])
    parser.add_argument("--fps", type=float, default=60.0)
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=360)
    parser.add_argument("--memory-minutes", type=float, default=0.0, help="also a velocity hold this long, its memory")
    parser.add_argument("--memory-only", action="store_true", help="only the memory run")
    args = parser.parse_args(argv)
    camera = {"fps": args.fps, "width": args.width, "height": args.height, "px_per_mm": args.width / 128.0}
    period_ms = BOX["period_ms"]
    with tempfile.TemporaryDirectory() as folder:
        data = Path(folder)
        if not args.memory_only:
            scenarios(data, camera, period_ms)
        if args.memory_minutes > 0:
            seconds = 60.0 * args.memory_minutes
            started = time.monotonic()
            status, _, dropped, memory = run(data, camera, {"mode": "velocity", "target_mm_s": 0.05, "duration_s": seconds},
                                             sample_memory=True, limits={"trial_duration_max_s": seconds + 60,
                                                                         "trial_heat_max_J": 5.0 * seconds})
            quarter = max(1, len(memory) // 4)
            print(f"memory over a {args.memory_minutes:g} min hold of 0.05 mm/s ({status.state}: {status.message}; "
                  f"{time.monotonic() - started:.0f} s): resident {memory[0]:.0f} MB at 1 s, "
                  f"median of the first quarter {np.median(memory[:quarter]):.0f} MB, of the last quarter "
                  f"{np.median(memory[-quarter:]):.0f} MB, peak {max(memory):.0f} MB")
            print(hold_growth(memory, seconds))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
