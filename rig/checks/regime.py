"""Does the regime detector agree with the twin's own contacts? The Fig. 16 grid, filmed.

Each trial of ``examples/fig16.toml`` runs on the twin's world (its deliberate
differences from the model on) with an ideal rectangular amplifier output at the
supply voltage the coil calibration gives for the trial's force; the twin camera
renders it at ``--frames-per-period`` frames per excitation period (default: the
detector's minimum, :func:`rig.data.regime.min_frame_rate_hz`), the production tracker
tracks the rendered frames, and :func:`rig.data.regime.detect_regime` judges the tracked
displacement. The truth is the world's: the magnet touched an end stop during the
window when its relative displacement reached G1 or went beyond -G2.

    python -m rig.checks.regime [--plan examples/fig16.toml] [--frames-per-period 18] [--jobs 2] [--seed 0]
"""

from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rig.assemble import coil_calibration, twin_camera_config
from rig.config import RigConfig
from rig.engine.plan import TrialSpec, expand, load_plan
from rig.data.regime import FRAMES_PER_PERIOD, RegimeEstimate, detect_regime
from rig.ports.tracker import VideoTracker
from sim_bench.camera import SyntheticCamera, Trajectory
from sim_bench.world import SquareWaveDrive, World, WorldConfig

PLAN = Path(__file__).resolve().parent.parent / "examples" / "fig16.toml"
PULSE_AT_S = 1.0
LEAD_S = 0.2
CONTACT_RECORD_S = 5e-5


@dataclass(frozen=True)
class CheckedTrial:
    """One trial: period [s], duty [-], frame rate [1/s], the twin's truth and the detector's estimate."""

    period: float
    duty: float
    fps: float
    touched: bool
    estimate: RegimeEstimate

    @property
    def agrees(self) -> bool:
        return self.estimate.impacting is not None and self.estimate.impacting == self.touched


def film_trial(trial: TrialSpec, fps: float, seed: int) -> CheckedTrial:
    """Run ``trial`` on the twin world, film it at ``fps`` [1/s], track and judge it."""
    config = RigConfig()
    coil = coil_calibration(config)
    world_config = WorldConfig(params=config.model_params(), coil_distance=coil.position, seed=seed,
                               record_dt=CONTACT_RECORD_S)
    volts = coil.voltage_for_force(trial.force, trial.period, trial.duty)
    end = PULSE_AT_S + trial.duration
    drive = SquareWaveDrive(trial.period, trial.duty, volts, t_start=PULSE_AT_S, cycles=trial.cycles)
    world = World(world_config, coil.drive, drive, 0.0)
    world.reset(PULSE_AT_S - LEAD_S)
    world.advance_to(end + 0.05)
    rows = world.trajectory()
    camera_config = twin_camera_config(config)
    camera = SyntheticCamera(camera_config.model_copy(update={"fps": fps, "exposure_s": min(camera_config.exposure, 1.0 / fps)}))
    film = Trajectory(rows[:, 0], rows[:, 1], (rows[:, 0] >= PULSE_AT_S) & (rows[:, 0] < end))
    times = PULSE_AT_S - LEAD_S + np.arange(int((LEAD_S + trial.duration) * fps)) / fps
    frames = [(camera.render(t, film, index=k)[0], float(t)) for k, t in enumerate(times)]
    tracked = VideoTracker(marker_mm=camera_config.marker_mm).track(frames, PULSE_AT_S, (trial.settle, trial.duration))
    since_pulse = rows[:, 0] - PULSE_AT_S
    inside = (since_pulse >= tracked.window[0]) & (since_pulse <= tracked.window[1])
    relative = rows[inside, 2]
    touched = bool(np.any(relative >= world.physical.gap1) or np.any(relative < -world.physical.gap2))
    estimate = detect_regime(tracked.t, tracked.x, tracked.uncertainty, tracked.lost, trial.period, trial.duty,
                             tracked.window)
    return CheckedTrial(trial.period, trial.duty, fps, touched, estimate)


def _film_indexed(job: tuple[TrialSpec, float, int]) -> CheckedTrial:
    trial, frames_per_period, seed = job
    return film_trial(trial, frames_per_period / trial.period, seed + trial.index)


def check(plan_path: Path, frames_per_period: float, jobs: int, seed: int) -> list[CheckedTrial]:
    """Every trial of the plan, filmed, tracked and judged (``jobs`` processes)."""
    trials = expand(load_plan(plan_path))
    work = [(trial, frames_per_period, seed) for trial in trials]
    if jobs <= 1:
        return [_film_indexed(job) for job in work]
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        return list(pool.map(_film_indexed, work))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m rig.checks.regime", description=__doc__.splitlines()[0])
    parser.add_argument("--plan", type=Path, default=PLAN, help="campaign plan (default examples/fig16.toml)")
    parser.add_argument("--frames-per-period", type=float, default=FRAMES_PER_PERIOD,
                        help=f"camera frames per excitation period (default {FRAMES_PER_PERIOD:g}, the detector's minimum)")
    parser.add_argument("--jobs", type=int, default=2, help="processes (default 2)")
    parser.add_argument("--seed", type=int, default=0, help="twin seed of the first trial (default 0)")
    args = parser.parse_args(argv)
    results = check(args.plan, args.frames_per_period, args.jobs, args.seed)
    print(f"{'T [ms]':>7} {'D':>5} {'fps':>6} {'twin':>6} {'camera':>7} {'conf':>5}  reason")
    for r in results:
        shown = {True: "impact", False: "none", None: "?"}
        print(f"{r.period * 1e3:7.1f} {r.duty:5.2f} {r.fps:6.0f} {shown[r.touched]:>6} {shown[r.estimate.impacting]:>7} "
              f"{r.estimate.confidence:5.2f}  {'' if r.agrees else '<- '}{r.estimate.reason}")
    agreeing = sum(r.agrees for r in results)
    undecided = sum(r.estimate.impacting is None for r in results)
    rates = sorted({round(r.fps) for r in results})
    print(f"agreement with the twin's contacts: {agreeing} of {len(results)} trials ({agreeing / len(results):.1%}; "
          f"{undecided} undecided) at {args.frames_per_period:g} frames per period "
          f"({rates[0]}-{rates[-1]} fps); the detector needs at least {FRAMES_PER_PERIOD:g} frames per period, "
          f"i.e. {FRAMES_PER_PERIOD:g}/T")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
