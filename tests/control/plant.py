"""A simple capsule for the controllers: each drive period it steps forward by the model's V_avg at
the command of the period before, times a factor (the friction's) and the square of the commanded
P_d over the table's, over the first part of the period, then sticks; filmed at a fixed frame
rate with Gaussian noise."""

from __future__ import annotations

import numpy as np

from rig.control import Command, FeedforwardTable, Stop

MOVING_FRACTION = 0.6
"""The part of each period in which the capsule steps [-]."""


class SteppingCapsule:
    """The plant. ``factor(t_s, x_m)`` scales the model's speed at time [s] and position [m]."""

    def __init__(self, table: FeedforwardTable, first: Command, factor=lambda t, x: 1.0):
        self.table, self.factor = table, factor
        self.command = first
        self.pending: Command | None = None
        self.boundary = 0.0
        self.x_boundary = 0.0
        self.step = 0.0
        self.period = first.period_s
        self.stopped_at: float | None = None
        self.commands: list[Command] = [first]

    def _speed(self, command: Command) -> float:
        u = command.duty if self.table.actuate == "duty" else command.period_s
        return self.table.velocity_at(u) * (command.force_N / self.table.force_N) ** 2

    def _advance(self, t: float) -> None:
        while t >= self.boundary + self.period:
            self.x_boundary += self.step
            self.boundary += self.period
            responding = self.command
            if self.pending is not None:
                self.command, self.pending = self.pending, None
            self.period = self.command.period_s
            self.step = self._speed(responding) * self.factor(self.boundary, self.x_boundary) * self.period

    def position(self, t: float) -> float:
        """Capsule position [m] at ``t`` [s]."""
        if self.stopped_at is not None:
            t = self.stopped_at
        self._advance(t)
        phase = (t - self.boundary) / self.period
        return self.x_boundary + self.step * min(1.0, phase / MOVING_FRACTION)

    def act(self, t: float, decision) -> None:
        """What the engine does with a controller's decision at frame time ``t`` [s]."""
        if isinstance(decision, Command):
            self.pending = decision
            self.commands.append(decision)
        elif isinstance(decision, Stop) and self.stopped_at is None:
            self.stopped_at = t


def run(controller, plant: SteppingCapsule, duration_s: float, fps: float = 60.0, sigma_m: float = 1e-5, seed: int = 0,
        confidence=lambda t: 1.0):
    """Film ``plant`` for ``duration_s`` [s], feed each frame to ``controller`` and act on its
    decisions; returns (frame times [s], true positions [m], decisions, states)."""
    rng = np.random.default_rng(seed)
    times = np.arange(0.0, duration_s, 1.0 / fps) + 0.25 / fps
    truth, decisions, states = [], [], []
    for t in times:
        x = plant.position(float(t))
        truth.append(x)
        c = confidence(t)
        measured = x + rng.normal(0.0, sigma_m) if c > 0 else float("nan")
        decision = controller.update(float(t), measured, c, sigma_m)
        plant.act(float(t), decision)
        decisions.append(decision)
        states.append(controller.state())
    return times, np.array(truth), decisions, states


def window_speeds(times, positions, start_s: float, end_s: float, width_s: float = 1.0) -> np.ndarray:
    """Mean speeds [m/s] of the true motion over consecutive windows of ``width_s`` [s]."""
    edges = np.arange(start_s, end_s + 1e-9, width_s)
    x = np.interp(edges, times, positions)
    return np.diff(x) / width_s
