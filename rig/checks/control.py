"""Do the controllers hold a speed and reach a place on the twin? Closed loop on its world.

The twin's world (``sim_bench.world``, its default deviations from the model on) is
integrated directly, as ``rig.adaptive.twin_trial`` does (no ports, no camera), driven by
a PWM output that takes each command at the first period boundary after the decision and
stops at once on a stop, ``LATENCY_S`` after the frame that caused it; the supply voltage
gives each command's P_d through the coil's pull at the start mark. The tracker is the
world's truth at 60 fps with Gaussian noise of σ = 0.01 mm. The feedforward is the Table 2
model with the coil's L/R, over duty in [0.3, 0.9] at T = 35 ms and P_d = 6.8 mN: the
model reaches 2.5 mm/s there on its non-impacting high-duty branch (D ≈ 0.88, A_f ≈ 10 mN),
where the twin's speed is least sensitive to friction (+15 % friction: −12 %).

1. Velocity: hold 2.5 mm/s for 8 s with the friction 15 % higher from 4 s on; each 1 s
   mean of the world's truth from 2 s to the end within ±10 %. The 8 s cover 20 mm, over
   which the twin's force falls by 18 % (its default falloff, 1 %/mm): with the friction
   step no setting of T = 26–70 ms and D = 0.3–0.9 at 6.8 mN that was tried reaches 2 mm/s
   there, so the run is made twice. With P_d trimmed as well (``ForceTrim`` within
   ``FORCE_TRIM``, the supply's voltage set between periods) it must hold the speed; at
   the supply voltage of the start mark it cannot, and the deviation guard must stop it.
2. Position: move 8 mm at 2.5 mm/s and stop (at the start mark's voltage); the capsule's
   resting place by the world's truth within ±0.5 mm of the goal.

    python -m rig.checks.control [--seeds 3]
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass

import numpy as np

from rig.control import Command, FeedforwardTable, ForceTrim, PositionController, Stop, VelocityController
from sim_bench.coil import CoilDrive
from sim_bench.params import ModelParams
from sim_bench.world import World, WorldConfig

START_S = 1.0
"""World time of the first pulse [s]."""
PERIOD_S = 35e-3
FORCE_N = 6.8e-3
DUTY_BOX = (0.3, 0.9)
FORCE_TRIM = ForceTrim((0.75 * FORCE_N, 1.5 * FORCE_N))
FPS = 60.0
SIGMA_M = 1e-5
LATENCY_S = 0.010
"""From a frame's time to its retune request or its stop reaching the PWM output [s]."""
SPEED_M_S = 2.5e-3
DURATION_S = 8.0
STEP_TIME_S = 4.0
STEP_FACTOR = 1.15
HOLD_FROM_S = 2.0
DISTANCE_M = 8e-3
POSITION_TIMEOUT_S = 10.0
SETTLE_AFTER_STOP_S = 0.5


class RetunableDrive:
    """A rectangular amplifier output from ``t_start`` [s] that takes a new command (period, duty
    and the voltage ``volts_for(force_N)`` [V]) at the first period boundary after it was asked
    for, and stops at once."""

    def __init__(self, command: Command, volts_for, t_start: float):
        self.volts_for = volts_for
        self._command = command
        self._pending: tuple[float, Command] | None = None
        self._periods: list[tuple[float, float, float, float]] = []
        self._next = t_start
        self._stop_at = math.inf

    def retune(self, t: float, command: Command) -> None:
        """Drive at ``command`` from the first boundary at or after ``t`` [s]."""
        self._pending = (t, command)

    def stop(self, t: float) -> None:
        """Output off from ``t`` [s] on."""
        self._stop_at = min(self._stop_at, t)

    def segments(self, t0: float, t1: float) -> list[tuple[float, float]]:
        while self._next < min(t1, self._stop_at):
            if self._pending is not None and self._pending[0] <= self._next:
                self._command, self._pending = self._pending[1], None
            command = self._command
            self._periods.append((self._next, command.period_s, command.duty, self.volts_for(command.force_N)))
            self._next += command.period_s
        self._periods = [p for p in self._periods if p[0] + p[1] > t0]
        edges = [(start + offset, level) for start, period, duty, volts in self._periods
                 for offset, level in ((0.0, volts), (duty * period, 0.0))]
        edges = sorted(e for e in edges if e[0] < self._stop_at) + [(self._stop_at, 0.0)]
        out = [(t0, 0.0)]
        for t, v in edges:
            if t <= t0:
                out[0] = (t0, v)
            elif t < t1 and v != out[-1][1]:
                out.append((t, v))
        return out


@dataclass(frozen=True)
class ClosedLoop:
    """A controlled run: frame times [s] from the first pulse, every decision with its time, and the world."""

    times: np.ndarray
    decisions: list[tuple[float, Command | Stop]]
    world: World

    def true_position(self, t: float | np.ndarray) -> np.ndarray:
        """The world's true displacement [m] at ``t`` [s] from the first pulse."""
        return self.world.capsule_position(np.asarray(t, dtype=float) + START_S)

    def window_speeds(self, start_s: float, end_s: float) -> np.ndarray:
        """The true mean speed [m/s] over each 1 s from ``start_s`` to ``end_s`` [s]."""
        edges = np.arange(start_s, end_s + 1e-9, 1.0)
        return np.diff(self.true_position(edges))


def feedforward(params: ModelParams = ModelParams(), coil: CoilDrive = CoilDrive()) -> FeedforwardTable:
    """The model's V_avg over the duty box at ``PERIOD_S`` and ``FORCE_N``, with the coil's L/R."""
    return FeedforwardTable.from_model(params, "duty", DUTY_BOX, PERIOD_S, FORCE_N, coil.time_constant, points=41)


def run_closed_loop(controller, config: WorldConfig, duration_s: float, seed: int, coil: CoilDrive = CoilDrive(),
                    after_stop_s: float = 0.0) -> ClosedLoop:
    """Drive a fresh world of ``config`` under ``controller`` for ``duration_s`` [s] (or until it
    stops, then ``after_stop_s`` [s] more), filmed by the noisy tracker."""
    rng = np.random.default_rng([seed, 7])
    pull = abs(float(coil.force_per_amp(config.coil_distance)))
    drive = RetunableDrive(controller.command, lambda force: force * coil.coil_resistance / pull, START_S)
    world = World(config, coil, drive, 0.0)
    world.reset(START_S)
    times = np.arange(0.0, duration_s, 1.0 / FPS) + rng.uniform(0.0, 1.0 / FPS)
    decisions, end, filmed = [], duration_s, 0
    for t in times:
        if t > end:
            break
        filmed += 1
        x = float(world.capsule_position(t + START_S)[0])
        decision = controller.update(float(t), x + rng.normal(0.0, SIGMA_M), 1.0, SIGMA_M)
        if isinstance(decision, Command):
            drive.retune(START_S + t + LATENCY_S, decision)
        elif isinstance(decision, Stop):
            drive.stop(START_S + t + LATENCY_S)
            end = min(end, t + after_stop_s)
        if decision is not None:
            decisions.append((float(t), decision))
    return ClosedLoop(times[:filmed], decisions, world)


def velocity_hold(seed: int = 0, table: FeedforwardTable | None = None, trim_force: bool = True) -> ClosedLoop:
    """Scenario 1: hold ``SPEED_M_S`` for ``DURATION_S`` with the friction step, P_d trimmed
    within ``FORCE_TRIM`` or at the start mark's supply voltage throughout."""
    config = WorldConfig(seed=seed, friction_step_time_s=STEP_TIME_S, friction_step_factor=STEP_FACTOR)
    controller = VelocityController(SPEED_M_S, table or feedforward(), force_trim=FORCE_TRIM if trim_force else None)
    return run_closed_loop(controller, config, DURATION_S, seed)


def position_move(seed: int = 0, table: FeedforwardTable | None = None) -> tuple[ClosedLoop, PositionController]:
    """Scenario 2: move ``DISTANCE_M`` at ``SPEED_M_S`` and stop; the run goes on
    ``SETTLE_AFTER_STOP_S`` after the stop so that the capsule has come to rest."""
    controller = PositionController(DISTANCE_M, table or feedforward(), SPEED_M_S)
    loop = run_closed_loop(controller, WorldConfig(seed=seed), POSITION_TIMEOUT_S, seed, after_stop_s=SETTLE_AFTER_STOP_S)
    return loop, controller


def held(loop: ClosedLoop) -> tuple[np.ndarray, bool]:
    """The 1 s means of the true speed over the run relative to the target, and whether each
    from ``HOLD_FROM_S`` on is within ±10 %."""
    speeds = loop.window_speeds(0.0, DURATION_S) / SPEED_M_S
    return speeds, bool(np.all(np.abs(speeds[int(HOLD_FROM_S):] - 1.0) <= 0.10))


def resting_error(loop: ClosedLoop) -> float:
    """Where the capsule came to rest by the world's truth, less the goal [m]."""
    return float(loop.true_position(loop.times[-1])[0]) - DISTANCE_M


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m rig.checks.control", description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3, help="twin worlds (parameter scatter) to run each scenario on")
    args = parser.parse_args(argv)
    table = feedforward()
    segment = table.segment_for(SPEED_M_S)
    duty, _ = segment.invert(SPEED_M_S)
    print(f"feedforward: T = {PERIOD_S * 1e3:g} ms, P_d = {FORCE_N * 1e3:g} mN, duty box {list(DUTY_BOX)}; "
          f"{SPEED_M_S * 1e3:g} mm/s at duty {duty:.3f} on the segment {[round(u, 3) for u in segment.u_range]} "
          f"(model A_f {segment.max_force_at(duty) * 1e3:.1f} mN)")
    failures = 0
    for trim_force in (True, False):
        for seed in range(args.seeds):
            loop = velocity_hold(seed, table, trim_force)
            speeds, ok = held(loop)
            stops = [(t, d) for t, d in loop.decisions if isinstance(d, Stop)]
            failures += ok != trim_force or (not trim_force and not stops)
            commands = [d for _, d in loop.decisions if isinstance(d, Command)]
            print(f"velocity, {'P_d trimmed' if trim_force else 'start-mark voltage'}, seed {seed}: 1 s means / target "
                  + " ".join(f"{v:.3f}" for v in speeds) + f" ({'held' if ok else 'not held'} from {HOLD_FROM_S:g} s); "
                  f"duty {min(c.duty for c in commands):.3f}..{max(c.duty for c in commands):.3f}, "
                  f"P_d {min(c.force_N for c in commands) * 1e3:.2f}..{max(c.force_N for c in commands) * 1e3:.2f} mN "
                  f"over {len(commands)} decisions"
                  + (f"; stopped at {stops[0][0]:.2f} s: {stops[0][1].reason}" if stops else ""))
    for seed in range(args.seeds):
        loop, controller = position_move(seed, table)
        stops = [(t, d) for t, d in loop.decisions if isinstance(d, Stop)]
        error = resting_error(loop)
        ok = bool(stops and stops[0][1].done and abs(error) <= 0.5e-3)
        failures += not ok
        stop = f"stopped at {stops[0][0]:.2f} s ({stops[0][1].reason})" if stops else "never stopped"
        print(f"position, seed {seed}: rests at {(DISTANCE_M + error) * 1e3:.3f} mm, error {error * 1e3:+.3f} mm "
              f"({'ok' if ok else 'FAIL'}); {stop}")
    return 1 if failures else 0


if __name__ == "__main__":
    raise SystemExit(main())
